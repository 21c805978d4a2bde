name: short/right_bowl_on_tray
scene: tray_bowls
instruction: put the black bowl on the right on the wooden tray
objects:
  movable: [black_bowl_1, black_bowl_2, salad_dressing_1, chocolate_pudding_1]
  surface: [table, wooden_tray_1]
layout:
  black_bowl_1: left
  black_bowl_2: right
init:
  - (handempty)
  - (on black_bowl_1 table)
  - (on black_bowl_2 table)
  - (on salad_dressing_1 table)
  - (on chocolate_pudding_1 table)
goal:
  - (on black_bowl_2 wooden_tray_1)
reference_plan:
  - (pick black_bowl_2 table)
  - (place black_bowl_2 wooden_tray_1)
plan_length: 2
