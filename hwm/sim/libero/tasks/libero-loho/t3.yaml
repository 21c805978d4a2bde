# LIBERO-LoHo task 3 (6 steps) in LIBERO's living-room scene (t3.bddl), with the wooden tray.
name: libero-loho/t3
scene: libero-living-room
instruction: put the alphabet soup, the cream cheese and the butter on the wooden tray
objects:
  movable: [alphabet_soup_1, cream_cheese_1, butter_1, tomato_sauce_1, ketchup_1]
  surface: [table, wooden_tray_1]
init:
  - (handempty)
  - (on alphabet_soup_1 table)
  - (on cream_cheese_1 table)
  - (on butter_1 table)
  - (on tomato_sauce_1 table)
  - (on ketchup_1 table)
goal:
  - (on alphabet_soup_1 wooden_tray_1)
  - (on cream_cheese_1 wooden_tray_1)
  - (on butter_1 wooden_tray_1)
reference_plan:
  - (pick alphabet_soup_1 table)
  - (place alphabet_soup_1 wooden_tray_1)
  - (pick cream_cheese_1 table)
  - (place cream_cheese_1 wooden_tray_1)
  - (pick butter_1 table)
  - (place butter_1 wooden_tray_1)
plan_length: 6
