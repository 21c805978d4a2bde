name: short/butter_out_of_basket
scene: basket
instruction: take the butter out of the basket and put it on the table
objects:
  movable: [alphabet_soup_1, butter_1, tomato_sauce_1, cream_cheese_1]
  surface: [table]
  container: [basket_1]
init:
  - (handempty)
  - (on alphabet_soup_1 table)
  - (in butter_1 basket_1)
  - (on tomato_sauce_1 table)
  - (on cream_cheese_1 table)
goal:
  - (on butter_1 table)
reference_plan:
  - (take-out butter_1 basket_1)
  - (place butter_1 table)
plan_length: 2
