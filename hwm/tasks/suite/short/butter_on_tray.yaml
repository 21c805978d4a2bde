name: short/butter_on_tray
scene: tray_pantry
instruction: put the butter on the wooden tray
objects:
  movable: [alphabet_soup_1, cream_cheese_1, butter_1, tomato_sauce_1]
  surface: [table, wooden_tray_1]
init:
  - (handempty)
  - (on alphabet_soup_1 table)
  - (on cream_cheese_1 table)
  - (on butter_1 table)
  - (on tomato_sauce_1 table)
goal:
  - (on butter_1 wooden_tray_1)
reference_plan:
  - (pick butter_1 table)
  - (place butter_1 wooden_tray_1)
plan_length: 2
