#!/usr/bin/env bash
# Parity of the Rust detector with onnxruntime-Python (issue 7): exports YOLO11n
# from yolo11n.yaml (random weights) with ultralytics, runs `stairsense detect
# --raw-out` and compares the raw output tensors (≤ 1e-4). Needs .venv-train
# (scripts/setup.sh). Usage: check-yolo-parity.sh [STAIRSENSE_BINARY]
set -euo pipefail
cd "$(dirname "$0")/.."
bin=${1:-target/ci/stairsense}
py=${YOLO_PARITY_PYTHON:-.venv-train/bin/python}
if [ ! -x "$py" ]; then
  echo "check-yolo-parity: $py not found: run scripts/setup.sh" >&2
  exit 1
fi
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
YOLO_OFFLINE=1 YOLO_CONFIG_DIR="$work/cfg" "$py" scripts/yolo_parity.py \
  --stairsense "$bin" --dump hw-mocks/dumps/upstairs.mcap --work "$work" --fusion-model models/fusion-mlp.onnx 2>&1 | grep -E '^(parity|preprocess|yolo parity)'
exit "${PIPESTATUS[0]}"
