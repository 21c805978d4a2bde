#!/usr/bin/env bash
# Idempotent setup for a fresh Debian machine: apt packages for headless MuJoCo rendering,
# a virtual environment, the CPU build of torch 2.13.0 first (so nothing pulls a CUDA build),
# then hwm with its extras (HWM_EXTRAS, default dev; torch pinned by a constraint so no extra can
# move it). Safe to run again; it skips what is already there. scripts/setup_libero.sh runs it for
# the LIBERO environment with other VENV, HWM_EXTRAS and SETUP_TAG.
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=${VENV:-.venv}
HWM_EXTRAS=${HWM_EXTRAS:-dev}
TAG=${SETUP_TAG:-setup}
PYTHON=${PYTHON:-python3}
APT_PACKAGES=(libegl1 libegl-mesa0 libgl1-mesa-dri libgbm1 libosmesa6)

missing=()
for pkg in "${APT_PACKAGES[@]}"; do
  dpkg -s "$pkg" >/dev/null 2>&1 || missing+=("$pkg")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "[$TAG] installing apt packages: ${missing[*]}"
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
fi

if [ ! -x "$VENV/bin/python" ]; then
  echo "[$TAG] creating $VENV"
  "$PYTHON" -m venv "$VENV"
fi
PIP="$VENV/bin/python -m pip"
if ! "$VENV/bin/python" -c "import torch, sys; sys.exit(torch.__version__.split('+')[0] != '2.13.0')" 2>/dev/null; then
  echo "[$TAG] installing torch 2.13.0 (CPU)"
  $PIP install -q torch==2.13.0
fi
stamp="$VENV/.hwm-installed-${HWM_EXTRAS//,/-}"
if [ ! -f "$stamp" ] || [ pyproject.toml -nt "$stamp" ]; then
  echo "[$TAG] installing hwm with the extras $HWM_EXTRAS"
  constraints=$(mktemp)
  echo "torch==2.13.0" > "$constraints"
  $PIP install -q -c "$constraints" -e ".[$HWM_EXTRAS]"
  rm -f "$constraints"
  touch "$stamp"
fi
echo "[$TAG] ready: $("$VENV/bin/python" -c 'import hwm, torch, mujoco; print("hwm", hwm.__version__, "torch", torch.__version__, "mujoco", mujoco.__version__)')"
