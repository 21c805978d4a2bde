#!/bin/bash
# VLA round 23 (session 23): the shipped policies (logic-guided r18, H-WM r19) fine-tuned with
# place_target=destination: during a place or put-in the grounding head and keypoint 0 (whose triangulation
# the policy reads) locate where the demonstration leaves the object instead of the held object. In session-22
# LoHo episodes the second and third tray places often put the object down on the first one (the policy goes to
# the first object's spot whatever stands there; with the true subgoal features too). Data: round 18's LoHo
# random-order demonstrations (same seeds) and 400 short-task demonstrations, rebuilt from seeds. 47 min on 2 cores
# (session 23). Resumable: finished datasets are skipped and training resumes from its checkpoints. Measured worse on
# VALID LoHo seeds than the shipped policies and not shipped (docs/vla.md, session 23).
source "$(dirname "$0")/vla_common.sh"
restore_policies 5884335 runs/r22
gen order_loho400t --tasks loho --episodes 400 --seed-offset 380000 --plan-order random
gen short400t --tasks short --episodes 400
gen valid60t --tasks short --episodes 60 --split valid  # the later --split wins
DATA="runs/data/order_loho400t runs/data/short400t"
OPTS="steps=3000 batch_size=32 warmup_steps=50 lr=1e-4 lead_in_frames=30 shift_pixels=[4,0] skip_injected=true command_input=true triangulate_target=true correction_weight=4 correction_frames=20 place_target=destination"
for v in logic hwm; do
  echo "$(date +%T) train $v r23"
  ENC=""; [ $v = hwm ] && ENC="--encoder checkpoints/tiny/encoder"
  hwm train vla --variant $v $ENC --data $DATA --val-data runs/data/valid60t --threads 2 --set $OPTS \
    'primitive_weights={"close-drawer drawer_1": 1.5}' init_from=runs/r22/vla-$v \
    --max-minutes 14 --checkpoint-every 500 --out runs/vla/${v}_r23 > $L/train_${v}_r23.log 2>&1
  test -f runs/vla/${v}_r23/model/config.json
done
echo "$(date +%T) done"
