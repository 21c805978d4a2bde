#!/bin/bash
# VLA round 25d (session 25): round 25's data (scripts/vla_round25.sh builds it) with goal_delta=true: the goal
# expert also reads f_goal - phi(the subtask's first agent-view frame) at phi's full 8x8 grid, through a
# zero-initialised projection. Round 25 alone did not make the policy follow the subgoal: with the same
# snapshot, goal images whose object stands 6-15 cm apart gave releases within 1 mm of each other (the pooled
# 4x4 goal tokens differ by 8-14%, the action chunk by 0.1%). Resumable.
source "$(dirname "$0")/vla_common.sh"
for d in spot_loho400t spot_short400t order_aim_loho300t aimn600t valid60t; do
  test -f runs/data/$d/DONE || { echo "runs/data/$d missing: run scripts/vla_round25.sh first"; exit 1; }; done
echo "$(date +%T) train hwm r25d"
hwm train vla --variant hwm --encoder checkpoints/tiny/encoder \
  --data runs/data/spot_loho400t runs/data/spot_short400t runs/data/order_aim_loho300t runs/data/aimn600t \
  --data-weights 2 1 1 1 --val-data runs/data/valid60t --threads 2 \
  --set steps=3000 batch_size=32 warmup_steps=50 lr=2e-4 lead_in_frames=30 'shift_pixels=[4,0]' skip_injected=true \
  command_input=true triangulate_target=true correction_weight=4 correction_frames=20 goal_delta=true \
  'primitive_weights={"close-drawer drawer_1": 1.5}' init_from=checkpoints/tiny/vla-hwm \
  --max-minutes 18 --checkpoint-every 500 --out runs/vla/hwm_r25d > $L/train_hwm_r25d.log 2>&1
test -f runs/vla/hwm_r25d/model/config.json
echo "$(date +%T) done"
