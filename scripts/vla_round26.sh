#!/bin/bash
# VLA round 26 (session 26): round 25f (scripts/vla_round25f.sh) continued on demonstrations whose places draw
# random spots on surfaces only (--place-spot random-surface): r25f follows its subgoal on the tray, but on the
# EVAL seeds it put the third object into the basket on top of the first twice as often as r19 (docs/vla.md,
# session 26); in containers the packing rule, read from the views, is the more precise guide. Resumable.
source "$(dirname "$0")/vla_common.sh"
test -f runs/vla/hwm_r25f/model/config.json || { echo "runs/vla/hwm_r25f missing: run scripts/vla_round25f.sh first"; exit 1; }
gen surf_loho400t --tasks loho --episodes 400 --seed-offset 430000 --plan-order random --place-spot random-surface
gen surf_short400t --tasks short --episodes 400 --seed-offset 440000 --place-spot random-surface
DATA="runs/data/surf_loho400t runs/data/surf_short400t runs/data/order_aim_loho300t runs/data/aimn600t" \
  train_spot r26 runs/vla/hwm_r25f/model 14 '{"close-drawer drawer_1": 1.5, "place wooden_tray_1": 3.0}' \
  steps=2500 lr=3e-4 goal_delta=true
echo "$(date +%T) done"
