# How each LIBERO-10 task reads its canonical atoms from LIBERO's state (hwm/sim/libero/suite.py). As in
# libero-loho/bindings.yaml, plus:
#   switches: our stove -> LIBERO's object whose Turnon predicate gives (turned-on STOVE)
#   init_states: the task's init states in LIBERO's init_files folder (FOLDER/NAME.pruned_init.npz: 50 flattened
#                MuJoCo states, read with numpy, no pickle); `reset(options={"init_state_index": i})` starts from one
# A region may name a LIBERO object instead of a region (the plates: (On ?o plate_1)), as LIBERO's goals do.
t1:
  bddl: t1.bddl
  init_states: libero_10/LIVING_ROOM_SCENE2_put_both_the_alphabet_soup_and_the_tomato_sauce_in_the_basket
  table: living_room_table
  regions:
    basket_1: (In ?o basket_1_contain_region)
t2:
  bddl: t2.bddl
  init_states: libero_10/LIVING_ROOM_SCENE2_put_both_the_cream_cheese_box_and_the_butter_in_the_basket
  table: living_room_table
  regions:
    basket_1: (In ?o basket_1_contain_region)
t3:
  bddl: t3.bddl
  init_states: libero_10/KITCHEN_SCENE3_turn_on_the_stove_and_put_the_moka_pot_on_it
  table: kitchen_table
  regions:
    flat_stove_1: (On ?o flat_stove_1_cook_region)
  switches:
    flat_stove_1: flat_stove_1
t4:
  bddl: t4.bddl
  init_states: libero_10/KITCHEN_SCENE4_put_the_black_bowl_in_the_bottom_drawer_of_the_cabinet_and_close_it
  table: kitchen_table
  regions:
    drawer_1: (In ?o white_cabinet_1_bottom_region)
    cabinet_top_1: (On ?o white_cabinet_1_top_side)
  drawers:
    drawer_1: white_cabinet_1_bottom_region
t5:
  bddl: t5.bddl
  init_states: libero_10/LIVING_ROOM_SCENE5_put_the_white_mug_on_the_left_plate_and_put_the_yellow_and_white_mug_on_the_right_plate
  table: living_room_table
  regions:
    plate_1: (On ?o plate_1)
    plate_2: (On ?o plate_2)
t6:
  bddl: t6.bddl
  init_states: libero_10/STUDY_SCENE1_pick_up_the_book_and_place_it_in_the_back_compartment_of_the_caddy
  table: study_table
  regions:
    caddy_back_1: (In ?o desk_caddy_1_back_contain_region)
t7:
  bddl: t7.bddl
  init_states: libero_10/LIVING_ROOM_SCENE6_put_the_white_mug_on_the_plate_and_put_the_chocolate_pudding_to_the_right_of_the_plate
  table: living_room_table
  regions:
    plate_1: (On ?o plate_1)
    right_of_plate_1: (On ?o living_room_table_plate_right_region)
t8:
  bddl: t8.bddl
  init_states: libero_10/LIVING_ROOM_SCENE1_put_both_the_alphabet_soup_and_the_cream_cheese_box_in_the_basket
  table: living_room_table
  regions:
    basket_1: (In ?o basket_1_contain_region)
t9:
  bddl: t9.bddl
  init_states: libero_10/KITCHEN_SCENE8_put_both_moka_pots_on_the_stove
  table: kitchen_table
  regions:
    flat_stove_1: (On ?o flat_stove_1_cook_region)
  switches:
    flat_stove_1: flat_stove_1
t10:
  bddl: t10.bddl
  init_states: libero_10/KITCHEN_SCENE6_put_the_yellow_and_white_mug_in_the_microwave_and_close_it
  table: kitchen_table
  regions:
    microwave_1: (In ?o microwave_1_heating_region)
  drawers:
    microwave_1: microwave_1
