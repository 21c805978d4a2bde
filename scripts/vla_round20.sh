#!/bin/bash
# VLA round 20 (session 20): DAgger recovery on the shipped round-19 H-WM policy's own states (it runs with
# the true f_goal), on the LoHo steps where its session-19 LoHo episodes failed first (the second picks of
# loho/t1 and loho/t5, the first pick of loho/t2 and the second tray place of loho/t4 twice), then the r19
# H-WM policy fine-tuned on round 19's data plus that set (sampling weights instead of repeated --data), and
# evaluated on 50 held-out layouts per primitive. Needs round 18's and 19's datasets
# (scripts/vla_round18.sh, scripts/vla_round19.sh). Resumable.
source "$(dirname "$0")/vla_common.sh"
# The r19 H-WM policy it starts from: checkpoints/tiny/vla-hwm as session 19 shipped it (commit 37e12b6).
restore_policies 37e12b6 runs/r19
for d in order_loho400t order_aim_loho300t aim800t aimn600t short400t valid60t rec19 rec19b; do
  test -f runs/data/$d/DONE || { echo "runs/data/$d missing: run scripts/vla_round18.sh and vla_round19.sh first"; exit 1; }; done
CASES="loho/t1:2 loho/t1:2 loho/t2:2 loho/t2:4 loho/t3:2 loho/t3:4 loho/t4:2 loho/t4:4 loho/t5:2 loho/t5:2 loho/t5:5
  loho/t1:0 loho/t2:0 loho/t2:0 loho/t3:0 loho/t4:0 loho/t5:0
  loho/t3:1 loho/t3:3 loho/t3:5 loho/t4:1 loho/t4:3 loho/t4:3 loho/t4:5 loho/t1:3 loho/t1:4
  short/butter_out_of_basket:0 short/butter_out_of_basket:0"
if [ ! -f runs/data/rec20/DONE ]; then
  echo "$(date +%T) recover rec20"
  hwm data recover --policy runs/r19/vla-hwm --encoder checkpoints/tiny/encoder --out runs/data/rec20 \
    --episodes 560 --seed-offset 410000 --policy-prefix --cases $CASES --workers 2 > $L/rec20.log 2>&1
  touch runs/data/rec20/DONE
fi
DATA="runs/data/order_loho400t runs/data/order_aim_loho300t runs/data/aim800t runs/data/aimn600t runs/data/short400t
  runs/data/rec19 runs/data/rec19b runs/data/rec20"
WEIGHTS="1 1 1 1 1 2 2 3"
OPTS="steps=3000 batch_size=32 warmup_steps=50 lr=1e-4 lead_in_frames=30 shift_pixels=[4,0] skip_injected=true command_input=true triangulate_target=true correction_weight=4 correction_frames=20"
echo "$(date +%T) train hwm r20"
hwm train vla --variant hwm --encoder checkpoints/tiny/encoder --data $DATA --data-weights $WEIGHTS \
  --val-data runs/data/valid60t --threads 2 --set $OPTS 'primitive_weights={"close-drawer drawer_1": 1.5}' \
  init_from=runs/vla/hwm_r19/model --max-minutes 15 --checkpoint-every 500 --out runs/vla/hwm_r20 \
  > $L/train_hwm_r20.log 2>&1
test -f runs/vla/hwm_r20/model/config.json
echo "$(date +%T) eval vla hwm r20"
hwm eval vla --model runs/vla/hwm_r20/model --layouts 50 --primitive "pick table" --primitive "take-out basket_1" \
  --primitive "close-drawer drawer_1" --set n_action_steps=2 --workers 2 --out runs/vla/hwm_r20/eval_n2 \
  > $L/evalvla_hwm_r20.log 2>&1
echo "$(date +%T) done"
