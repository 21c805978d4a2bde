#!/bin/bash
# VLA round 18 (session 18): rebuild its data from seeds, fine-tune the r11 policies (logic-guided, then H-WM)
# on it, and evaluate both on 50 held-out layouts per primitive. About 70 min on 2 cores (session 18). Resumable: finished
# datasets are skipped and training resumes from its checkpoints.
source "$(dirname "$0")/vla_common.sh"
# The r11 policies it starts from: checkpoints/tiny before round 18 shipped (commit 45273f4).
restore_policies 45273f4 runs/r11
gen order_loho400t --tasks loho --episodes 400 --seed-offset 380000 --plan-order random
gen order_aim_loho300t --tasks loho --episodes 300 --seed-offset 390000 --aim-error 0.7 --aim-height 0 1 --plan-order random
gen aim800t --tasks short --episodes 800 --seed-offset 300000 --aim-error 0.7
gen aimn600t --tasks short --episodes 600 --seed-offset 360000 --aim-error 0.8 --aim-offset 0.008 0.03 --aim-height 0 0.25
gen short400t --tasks short --episodes 400
gen valid60t --tasks short --episodes 60 --split valid  # the later --split wins
DATA="runs/data/order_loho400t runs/data/order_aim_loho300t runs/data/aim800t runs/data/aimn600t runs/data/short400t"
OPTS="steps=4000 batch_size=32 warmup_steps=50 lr=2e-4 lead_in_frames=30 shift_pixels=[4,0] skip_injected=true command_input=true triangulate_target=true correction_weight=4 correction_frames=20"
echo "$(date +%T) train logic r18"
hwm train vla --variant logic --data $DATA --val-data runs/data/valid60t --threads 2 --set $OPTS \
  'primitive_weights={"close-drawer drawer_1": 1.5}' init_from=runs/r11/vla-logic \
  --max-minutes 16 --checkpoint-every 500 --out runs/vla/logic_r18 > $L/train_logic_r18.log 2>&1
test -f runs/vla/logic_r18/model/config.json
echo "$(date +%T) train hwm r18"
hwm train vla --variant hwm --encoder checkpoints/tiny/encoder --data $DATA --val-data runs/data/valid60t --threads 2 --set $OPTS \
  'primitive_weights={"close-drawer drawer_1": 1.5}' init_from=runs/r11/vla-hwm+runs/vla/logic_r18/model \
  --max-minutes 17 --checkpoint-every 500 --out runs/vla/hwm_r18 > $L/train_hwm_r18.log 2>&1
test -f runs/vla/hwm_r18/model/config.json
eval_primitives r18
echo "$(date +%T) done"
