# LIBERO-LoHo task 5 (7 steps) in LIBERO's kitchen scene (t5.bddl): task 1's layout, the top drawer starts open.
name: libero-loho/t5
scene: libero-kitchen
instruction: put the back butter and the chocolate pudding in the top drawer, close it, and put the black bowl on top of the cabinet
objects:
  movable: [butter_1, butter_2, chocolate_pudding_1, akita_black_bowl_1]
  surface: [table, cabinet_top_1]
  drawer: [drawer_1]
init:
  - (handempty)
  - (open drawer_1)
  - (on butter_1 table)
  - (on butter_2 table)
  - (on chocolate_pudding_1 table)
  - (on akita_black_bowl_1 table)
goal:
  - (in butter_2 drawer_1)
  - (in chocolate_pudding_1 drawer_1)
  - (closed drawer_1)
  - (on akita_black_bowl_1 cabinet_top_1)
reference_plan:
  - (pick butter_2 table)
  - (put-in butter_2 drawer_1)
  - (pick chocolate_pudding_1 table)
  - (put-in chocolate_pudding_1 drawer_1)
  - (close-drawer drawer_1)
  - (pick akita_black_bowl_1 table)
  - (place akita_black_bowl_1 cabinet_top_1)
plan_length: 7
