#!/bin/bash
# VLA rounds 25e and 25f (session 25): round 25d (scripts/vla_round25d.sh) continued twice, 2500 steps each at
# lr 3e-4 with the tray places drawn 3x, on round 25's data. r25d's releases did not move with the subgoal; after
# 25e they moved a little (1.1 cm nearer the goal's spot on average), after 25f 3 cm, and its tray places from
# the expert's prefix hold with the true subgoal in 16 of 16 VALID loho/t3-t4 places (docs/vla.md, session 25).
# Packaged as runs/ckpt25f (checkpoints/tiny with this policy as vla-hwm). Resumable.
source "$(dirname "$0")/vla_common.sh"
test -f runs/vla/hwm_r25d/model/config.json || { echo "runs/vla/hwm_r25d missing: run scripts/vla_round25d.sh first"; exit 1; }
prev=runs/vla/hwm_r25d/model
for r in r25e r25f; do
  train_spot $r $prev 14 '{"close-drawer drawer_1": 1.5, "place wooden_tray_1": 3.0}' steps=2500 lr=3e-4 goal_delta=true
  prev=runs/vla/hwm_$r/model
done
echo "$(date +%T) done"
