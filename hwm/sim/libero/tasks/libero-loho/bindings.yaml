# How each task of this suite reads its canonical atoms from LIBERO's state (hwm/sim/libero/suite.py).
#   bddl:    the task's LIBERO problem file (LIBERO builds the scene from it and checks its goal)
#   table:   LIBERO's table fixture: (on ?o table) holds for an object that is not held, not in or on another
#            region below, and touches the table (LIBERO keeps no object state for its table)
#   regions: our region -> a LIBERO predicate on ?o: (in|on ?o REGION) holds where that predicate does and the
#            object is not held; the first listed region that holds wins
#   drawers: our drawer -> LIBERO's articulated region: (closed DRAWER) where LIBERO's Close holds, else (open DRAWER)
# Objects keep LIBERO's names in the task files, so they need no mapping.
t1:
  bddl: t1.bddl
  table: kitchen_table
  regions:
    drawer_1: (In ?o wooden_cabinet_1_top_region)
    cabinet_top_1: (On ?o wooden_cabinet_1_top_side)
  drawers:
    drawer_1: wooden_cabinet_1_top_region
t2:
  bddl: t2.bddl
  table: living_room_table
  regions:
    basket_1: (In ?o basket_1_contain_region)
t3:
  bddl: t3.bddl
  table: living_room_table
  regions:
    wooden_tray_1: (In ?o wooden_tray_1_contain_region)
t4:
  bddl: t4.bddl
  table: living_room_table
  regions:
    wooden_tray_1: (In ?o wooden_tray_1_contain_region)
t5:
  bddl: t5.bddl
  table: kitchen_table
  regions:
    drawer_1: (In ?o wooden_cabinet_1_top_region)
    cabinet_top_1: (On ?o wooden_cabinet_1_top_side)
  drawers:
    drawer_1: wooden_cabinet_1_top_region
