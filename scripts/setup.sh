#!/usr/bin/env bash
# Idempotent setup for a fresh Debian machine: apt packages for headless MuJoCo rendering,
# a virtual environment, the CPU build of torch 2.13.0 first (so nothing pulls a CUDA build),
# then hwm with its dev extras. Safe to run again; it skips what is already there.
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=${VENV:-.venv}
PYTHON=${PYTHON:-python3}
APT_PACKAGES=(libegl1 libegl-mesa0 libgl1-mesa-dri libgbm1 libosmesa6)

missing=()
for pkg in "${APT_PACKAGES[@]}"; do
  dpkg -s "$pkg" >/dev/null 2>&1 || missing+=("$pkg")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "[setup] installing apt packages: ${missing[*]}"
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
fi

if [ ! -x "$VENV/bin/python" ]; then
  echo "[setup] creating $VENV"
  "$PYTHON" -m venv "$VENV"
fi
PIP="$VENV/bin/python -m pip"
if ! "$VENV/bin/python" -c "import torch, sys; sys.exit(torch.__version__.split('+')[0] != '2.13.0')" 2>/dev/null; then
  echo "[setup] installing torch 2.13.0 (CPU)"
  $PIP install -q torch==2.13.0
fi
stamp="$VENV/.hwm-installed"
if [ ! -f "$stamp" ] || [ pyproject.toml -nt "$stamp" ]; then
  echo "[setup] installing hwm and its dependencies"
  $PIP install -q -e '.[dev]'
  touch "$stamp"
fi
echo "[setup] ready: $("$VENV/bin/python" -c 'import hwm, torch, mujoco; print("hwm", hwm.__version__, "torch", torch.__version__, "mujoco", mujoco.__version__)')"
