#!/bin/bash
# VLA round 25d (session 25): round 25's data (scripts/vla_round25.sh builds it) with goal_delta=true: the goal
# expert also reads f_goal - phi(the subtask's first agent-view frame) at phi's full 8x8 grid, through a
# zero-initialised projection. Round 25 alone did not make the policy follow the subgoal: with the same
# snapshot, goal images whose object stands 6-15 cm apart gave releases within 1 mm of each other (the pooled
# 4x4 goal tokens differ by 8-14%, the action chunk by 0.1%). Resumable.
source "$(dirname "$0")/vla_common.sh"
for d in spot_loho400t spot_short400t order_aim_loho300t aimn600t valid60t; do
  test -f runs/data/$d/DONE || { echo "runs/data/$d missing: run scripts/vla_round25.sh first"; exit 1; }; done
train_spot r25d checkpoints/tiny/vla-hwm 18 '{"close-drawer drawer_1": 1.5}' steps=3000 lr=2e-4 goal_delta=true
echo "$(date +%T) done"
