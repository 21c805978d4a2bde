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
