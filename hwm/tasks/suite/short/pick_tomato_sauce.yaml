name: short/pick_tomato_sauce
scene: basket
instruction: pick up the tomato sauce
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
  - (grasped tomato_sauce_1)
reference_plan:
  - (pick tomato_sauce_1 table)
plan_length: 1
