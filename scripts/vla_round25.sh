#!/bin/bash
# VLA round 25 (session 25): the shipped H-WM policy (r19) fine-tuned on demonstrations whose places put the
# object on a random clear spot (`hwm data generate --place-spot random`). Session 25's probe found that the
# shipped H-WM policy releases a held object at the same point whatever spot its subgoal image shows (to the
# millimetre, scripts/goal_follow_probe.py): with the expert's deterministic packing rule the subgoal never told
# it anything its own view did not, so the goal expert was never needed for where. With random spots only the
# subgoal says where. Round 18's corrections (order_aim_loho300t, aimn600t; the expert's own spots) are rebuilt
# from the same seeds so the fine-tune keeps them. Resumable: finished datasets are skipped, training resumes.
source "$(dirname "$0")/vla_common.sh"
gen spot_loho400t --tasks loho --episodes 400 --seed-offset 410000 --plan-order random --place-spot random
gen spot_short400t --tasks short --episodes 400 --seed-offset 420000 --place-spot random
gen order_aim_loho300t --tasks loho --episodes 300 --seed-offset 390000 --aim-error 0.7 --aim-height 0 1 --plan-order random
gen aimn600t --tasks short --episodes 600 --seed-offset 360000 --aim-error 0.8 --aim-offset 0.008 0.03 --aim-height 0 0.25
gen valid60t --tasks short --episodes 60 --split valid  # the later --split wins
train_spot r25 checkpoints/tiny/vla-hwm 16 '{"close-drawer drawer_1": 1.5}' steps=3000 lr=1e-4
echo "$(date +%T) done"
