#!/bin/bash
# VLA round 19 (session 19): DAgger recovery on the round-18 policy's own LoHo states (picks after its own
# put-in/place/close and the first picks, the tray places and put-ins, where a release off target is rewound to before it, the closes,
# take-outs), then the round-18 policies fine-tuned on round 18's
# mix plus that recovery data (listed 3 times: oversampled x3), and both evaluated on 50 held-out layouts per
# primitive. Needs round 18's datasets (scripts/vla_round18.sh builds them from seeds). Resumable.
source "$(dirname "$0")/vla_common.sh"
# The r18 policies it starts from: checkpoints/tiny as round 18 shipped them (commit 6675a4b).
restore_policies 6675a4b runs/r18
for d in order_loho400t order_aim_loho300t aim800t aimn600t short400t valid60t; do
  test -f runs/data/$d/DONE || { echo "runs/data/$d missing: run scripts/vla_round18.sh first"; exit 1; }; done
CASES="loho/t1:2 loho/t2:2 loho/t2:4 loho/t3:2 loho/t3:4 loho/t4:2 loho/t4:4 loho/t5:2 loho/t5:5
  loho/t3:1 loho/t3:3 loho/t3:5 loho/t4:1 loho/t4:3 loho/t4:5 loho/t1:3 loho/t2:3 loho/t5:3 loho/t1:4 loho/t5:4
  short/butter_out_of_basket:0 short/butter_out_of_basket:0"
if [ ! -f runs/data/rec19/DONE ]; then
  echo "$(date +%T) recover rec19"
  hwm data recover --policy runs/r18/vla-logic --out runs/data/rec19 --episodes 440 --seed-offset 400000 \
    --policy-prefix --cases $CASES --workers 2 > $L/rec19.log 2>&1
  touch runs/data/rec19/DONE
fi
# The first picks of the five LoHo tasks, from the policy's own approach (seeds after rec19's).
if [ ! -f runs/data/rec19b/DONE ]; then
  echo "$(date +%T) recover rec19b"
  hwm data recover --policy runs/r18/vla-logic --out runs/data/rec19b --episodes 100 --seed-offset 400500 \
    --cases loho/t1:0 loho/t2:0 loho/t3:0 loho/t4:0 loho/t5:0 --workers 2 > $L/rec19b.log 2>&1
  touch runs/data/rec19b/DONE
fi
R="runs/data/rec19 runs/data/rec19b"
DATA="runs/data/order_loho400t runs/data/order_aim_loho300t runs/data/aim800t runs/data/aimn600t runs/data/short400t $R $R $R"
OPTS="steps=3000 batch_size=32 warmup_steps=50 lr=1e-4 lead_in_frames=30 shift_pixels=[4,0] skip_injected=true command_input=true triangulate_target=true correction_weight=4 correction_frames=20"
echo "$(date +%T) train logic r19"
hwm train vla --variant logic --data $DATA --val-data runs/data/valid60t --threads 2 --set $OPTS \
  'primitive_weights={"close-drawer drawer_1": 1.5}' init_from=runs/r18/vla-logic \
  --max-minutes 14 --checkpoint-every 500 --out runs/vla/logic_r19 > $L/train_logic_r19.log 2>&1
test -f runs/vla/logic_r19/model/config.json
echo "$(date +%T) train hwm r19"
hwm train vla --variant hwm --encoder checkpoints/tiny/encoder --data $DATA --val-data runs/data/valid60t --threads 2 --set $OPTS \
  'primitive_weights={"close-drawer drawer_1": 1.5}' init_from=runs/r18/vla-hwm \
  --max-minutes 15 --checkpoint-every 500 --out runs/vla/hwm_r19 > $L/train_hwm_r19.log 2>&1
test -f runs/vla/hwm_r19/model/config.json
eval_primitives r19
echo "$(date +%T) done"
