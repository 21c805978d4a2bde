# LIBERO-LoHo task 4 (6 steps) in LIBERO's living-room scene (t4.bddl), with the wooden tray and two bowls.
name: libero-loho/t4
scene: libero-living-room
instruction: put the black bowl on the left, the salad dressing and the chocolate pudding on the wooden tray
objects:
  movable: [akita_black_bowl_1, akita_black_bowl_2, new_salad_dressing_1, chocolate_pudding_1]
  surface: [table, wooden_tray_1]
init:
  - (handempty)
  - (on akita_black_bowl_1 table)
  - (on akita_black_bowl_2 table)
  - (on new_salad_dressing_1 table)
  - (on chocolate_pudding_1 table)
goal:
  - (on akita_black_bowl_1 wooden_tray_1)
  - (on new_salad_dressing_1 wooden_tray_1)
  - (on chocolate_pudding_1 wooden_tray_1)
reference_plan:
  - (pick akita_black_bowl_1 table)
  - (place akita_black_bowl_1 wooden_tray_1)
  - (pick new_salad_dressing_1 table)
  - (place new_salad_dressing_1 wooden_tray_1)
  - (pick chocolate_pudding_1 table)
  - (place chocolate_pudding_1 wooden_tray_1)
plan_length: 6
