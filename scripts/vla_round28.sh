#!/bin/bash
# VLA round 28 (session 28): the shipped H-WM policy (r19) taught to go where a point says. Session 27's policies
# read the destination head's point only through the goal tokens and moved with it but not onto it; here every
# place / put-in row of training reads the *true* destination plus 1.5 cm of noise (destination_input=demo, about
# the head's error on f_pred), in the goal tokens and in every action token (destination_action), while half of
# the rows read the VWM's f_pred (goal_pred_mix=0.5) so that the point is the sharp cue. At run time the point is
# the head's, refitted on f_pred afterwards (r28d, the policy measured). Round 25's data (scripts/vla_round25.sh
# builds it); resumable.
source "$(dirname "$0")/vla_common.sh"
for d in spot_loho400t spot_short400t order_aim_loho300t aimn600t valid60t; do
  test -f runs/data/$d/DONE || { echo "runs/data/$d missing: run the gen lines of scripts/vla_round25.sh"; exit 1; }; done
[ -f runs/vla/hwm_r28/model/config.json ] && [ -f runs/vla/hwm_r28/checkpoints/step-0004000/trainer_state.json ] ||
train_spot r28 checkpoints/tiny/vla-hwm 24 '{"close-drawer drawer_1": 1.5, "place wooden_tray_1": 3.0}' steps=4000 \
  lr=3e-4 goal_destination=true destination_input=demo destination_action=true goal_pred_mix=0.5 \
  vwm_path=checkpoints/tiny/vwm
if [ ! -f runs/vla/hwm_r28d/model/destination_fit.json ]; then
  echo "$(date +%T) refit the destination head"
  hwm train vla-destination --policy runs/vla/hwm_r28/model --data runs/data/order_aim_loho300t runs/data/aimn600t \
    --max-episodes 300 --out runs/vla/hwm_r28d/model --threads 1 > $L/dest_r28d.log 2>&1
fi
echo "$(date +%T) done"
