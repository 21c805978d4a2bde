#!/bin/bash
# VLA round 27 (session 27): r25f (scripts/vla_round25f.sh, packaged as runs/ckpt25f) + the destination head
# (VlaConfig.goal_destination): the goal expert also reads where the subgoal puts the subtask's object, as a point,
# predicted from phi's full grid. 3000 steps at lr 3e-4 on round 25's data, tray places drawn 3x. Resumable.
source "$(dirname "$0")/vla_common.sh"
test -f runs/ckpt25f/vla-hwm/config.json || { echo "runs/ckpt25f missing: run scripts/vla_round25f.sh and package it"; exit 1; }
train_spot r27 runs/ckpt25f/vla-hwm 18 '{"close-drawer drawer_1": 1.5, "place wooden_tray_1": 3.0}' steps=3000 lr=3e-4 \
  goal_delta=true goal_destination=true
echo "$(date +%T) done"
