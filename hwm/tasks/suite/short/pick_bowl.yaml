name: short/pick_bowl
scene: cabinet
instruction: pick up the black bowl
objects:
  movable: [butter_1, butter_2, chocolate_pudding_1, black_bowl_1]
  surface: [table, cabinet_top_1]
  drawer: [drawer_1]
layout:
  butter_1: front
  butter_2: back
init:
  - (handempty)
  - (open drawer_1)
  - (on butter_1 table)
  - (on butter_2 table)
  - (on chocolate_pudding_1 table)
  - (on black_bowl_1 table)
goal:
  - (grasped black_bowl_1)
reference_plan:
  - (pick black_bowl_1 table)
plan_length: 1
