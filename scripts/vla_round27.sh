#!/bin/bash
# VLA round 27 (session 27): r25f (scripts/vla_round25f.sh, packaged as runs/ckpt25f) + the destination head
# (VlaConfig.goal_destination): the goal expert also reads where the subgoal puts a placed object, as a point,
# predicted from phi's full grid. 3000 steps at lr 3e-4 on round 25's data, tray places drawn 3x (r27); then the
# head alone refitted on the visual world model's f_pred (and f_goal) of packing-rule demonstrations (r27d), which
# is the policy the runtime is measured with (runs/ckpt27d, docs/vla.md session 27). Resumable.
source "$(dirname "$0")/vla_common.sh"
test -f runs/ckpt25f/vla-hwm/config.json || { echo "runs/ckpt25f missing: run scripts/vla_round25f.sh and package it"; exit 1; }
[ -f runs/vla/hwm_r27/model/config.json ] && [ -f runs/vla/hwm_r27/checkpoints/step-0003000/trainer_state.json ] ||
train_spot r27 runs/ckpt25f/vla-hwm 18 '{"close-drawer drawer_1": 1.5, "place wooden_tray_1": 3.0}' steps=3000 lr=3e-4 \
  goal_delta=true goal_destination=true
if [ ! -f runs/vla/hwm_r27d/model/destination_fit.json ]; then
  echo "$(date +%T) refit the destination head"
  hwm train vla-destination --policy runs/vla/hwm_r27/model --data runs/data/order_aim_loho300t runs/data/aimn600t \
    --max-episodes 300 --out runs/vla/hwm_r27d/model --threads 1 > $L/dest_r27d.log 2>&1
fi
echo "$(date +%T) done"
# Round 27m: r27d continued with half of the training rows reading the VWM's f_pred instead of f_goal
# (goal_pred_mix=0.5), so that the goal tokens are as blurred as at run time and the destination point is worth reading.
train_spot r27m runs/vla/hwm_r27d/model 18 '{"close-drawer drawer_1": 1.5, "place wooden_tray_1": 3.0}' steps=2500 \
  lr=2e-4 goal_delta=true goal_destination=true goal_pred_mix=0.5 vwm_path=checkpoints/tiny/vwm
echo "$(date +%T) done r27m"
