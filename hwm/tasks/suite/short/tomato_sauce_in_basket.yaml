name: short/tomato_sauce_in_basket
scene: basket
instruction: put the tomato sauce in the basket
objects:
  movable: [alphabet_soup_1, butter_1, tomato_sauce_1, cream_cheese_1]
  surface: [table]
  container: [basket_1]
init:
  - (handempty)
  - (on alphabet_soup_1 table)
  - (on butter_1 table)
  - (on tomato_sauce_1 table)
  - (on cream_cheese_1 table)
goal:
  - (in tomato_sauce_1 basket_1)
reference_plan:
  - (pick tomato_sauce_1 table)
  - (put-in tomato_sauce_1 basket_1)
plan_length: 2
