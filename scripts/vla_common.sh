# Sourced by the scripts/vla_round*.sh: environment, logs folder, and the helpers they share.
set -euo pipefail
cd "$(dirname "$0")/.."
source .venv/bin/activate
export MUJOCO_GL=egl
L=runs/logs; mkdir -p $L

# gen NAME ARGS...: runs/data/NAME from `hwm data generate --split train --workers 2 ARGS` (a later --split wins);
# skipped when it has a DONE marker, so a killed script resumes.
gen() { local out=$1; shift; if [ -f runs/data/$out/DONE ]; then echo "have $out"; return; fi
  echo "$(date +%T) generate $out"; hwm data generate --out runs/data/$out --split train --workers 2 "$@" > $L/gen_$out.log 2>&1
  touch runs/data/$out/DONE; echo "$(date +%T) done $out"; }

# restore_policies COMMIT DIR: checkpoints/tiny/vla-{logic,hwm} as of COMMIT into DIR (skips files already there).
restore_policies() { local commit=$1 dir=$2 c f
  for c in vla-logic vla-hwm; do mkdir -p $dir/$c
    for f in config.json model.safetensors normalization.json; do
      [ -f $dir/$c/$f ] || git show $commit:checkpoints/tiny/$c/$f > $dir/$c/$f; done; done; }

# eval_primitives ROUND: both policies of runs/vla/{logic,hwm}_ROUND on 50 held-out layouts per primitive.
eval_primitives() { local r=$1 v
  for v in logic hwm; do
    echo "$(date +%T) eval vla $v $r"
    hwm eval vla --model runs/vla/${v}_$r/model --layouts 50 --primitive "pick table" --primitive "take-out basket_1" \
      --primitive "close-drawer drawer_1" --set n_action_steps=2 --workers 2 --out runs/vla/${v}_$r/eval_n2 \
      > $L/evalvla_${v}_$r.log 2>&1
  done; }

# train_spot NAME INIT MINUTES PRIMITIVE_WEIGHTS SET...: the H-WM policy of session 25's rounds, runs/vla/hwm_NAME,
# warm-started from INIT on round 25's data (scripts/vla_round25.sh; $DATA, if set, names four other folders in
# the same roles); SET adds or overrides --set options.
train_spot() { local name=$1 init=$2 minutes=$3 weights=$4; shift 4
  echo "$(date +%T) train hwm $name"
  hwm train vla --variant hwm --encoder checkpoints/tiny/encoder \
    --data ${DATA:-runs/data/spot_loho400t runs/data/spot_short400t runs/data/order_aim_loho300t runs/data/aimn600t} \
    --data-weights 2 1 1 1 --val-data runs/data/valid60t --threads 2 \
    --set batch_size=32 warmup_steps=50 lead_in_frames=30 'shift_pixels=[4,0]' skip_injected=true \
    command_input=true triangulate_target=true correction_weight=4 correction_frames=20 \
    "primitive_weights=$weights" init_from=$init "$@" \
    --max-minutes $minutes --checkpoint-every 500 --out runs/vla/hwm_$name > $L/train_hwm_$name.log 2>&1
  test -f runs/vla/hwm_$name/model/config.json; }
