# LIBERO-LoHo task 2 (6 steps) in LIBERO's living-room scene (t2.bddl), with the basket.
name: libero-loho/t2
scene: libero-living-room
instruction: put the alphabet soup, the butter and the tomato sauce in the basket
objects:
  movable: [alphabet_soup_1, butter_1, tomato_sauce_1, cream_cheese_1, ketchup_1, orange_juice_1, milk_1]
  surface: [table]
  container: [basket_1]
init:
  - (handempty)
  - (on alphabet_soup_1 table)
  - (on butter_1 table)
  - (on tomato_sauce_1 table)
  - (on cream_cheese_1 table)
  - (on ketchup_1 table)
  - (on orange_juice_1 table)
  - (on milk_1 table)
goal:
  - (in alphabet_soup_1 basket_1)
  - (in butter_1 basket_1)
  - (in tomato_sauce_1 basket_1)
reference_plan:
  - (pick alphabet_soup_1 table)
  - (put-in alphabet_soup_1 basket_1)
  - (pick butter_1 table)
  - (put-in butter_1 basket_1)
  - (pick tomato_sauce_1 table)
  - (put-in tomato_sauce_1 basket_1)
plan_length: 6
