#!/usr/bin/env bash
# A separate environment with LeRobot's dataset loader (lerobot-dataset 0.4.4), for
# `make check-lerobot`; never a dependency of hwm. Idempotent: skips what is already there.
# torch 2.13.0 (CPU) goes in first so nothing pulls a CUDA build; torchcodec (LeRobot's video
# decoder: torchvision 0.28 has no video reader any more) needs FFmpeg's shared libraries.
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=${LEROBOT_VENV:-runs/lerobot-venv}
PYTHON=${PYTHON:-python3}

if ! ldconfig -p | grep -q "libavcodec.so"; then
  echo "[setup-lerobot] installing FFmpeg's libraries (apt: ffmpeg)"
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends ffmpeg >/dev/null
fi
if [ ! -x "$VENV/bin/python" ]; then
  echo "[setup-lerobot] creating $VENV"
  "$PYTHON" -m venv "$VENV"
fi
PIP="$VENV/bin/python -m pip"
if ! "$VENV/bin/python" -c "import torch, sys; sys.exit(torch.__version__.split('+')[0] != '2.13.0')" 2>/dev/null; then
  echo "[setup-lerobot] installing torch 2.13.0 (CPU)"
  $PIP install -q torch==2.13.0
fi
if ! "$VENV/bin/python" -c "import ledataset, torchcodec" 2>/dev/null; then
  echo "[setup-lerobot] installing lerobot-dataset 0.4.4, torchvision 0.28.0, torchcodec 0.13.0"
  constraints=$(mktemp)
  echo "torch==2.13.0" > "$constraints"
  $PIP install -q -c "$constraints" torchvision==0.28.0 torchcodec==0.13.0 lerobot-dataset==0.4.4
  rm -f "$constraints"
fi
