# LIBERO-LoHo task 1 (5 steps) in LIBERO's kitchen scene (t1.bddl): the top drawer starts open.
# Objects keep LIBERO's names; bindings.yaml says how each atom is read from LIBERO's state.
name: libero-loho/t1
scene: libero-kitchen
instruction: put the front butter and the chocolate pudding in the top drawer of the cabinet and close it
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
  - (in butter_1 drawer_1)
  - (in chocolate_pudding_1 drawer_1)
  - (closed drawer_1)
reference_plan:
  - (pick butter_1 table)
  - (put-in butter_1 drawer_1)
  - (pick chocolate_pudding_1 table)
  - (put-in chocolate_pudding_1 drawer_1)
  - (close-drawer drawer_1)
plan_length: 5
