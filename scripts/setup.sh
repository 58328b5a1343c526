#!/usr/bin/env bash
# Installs what a fresh Debian 12 machine lacks for building and testing stairsense.
# Idempotent: skips what is already there. Needs root (or sudo) for apt.
# With --build: only the system packages the build needs (scripts/demo.sh).
set -euo pipefail
cd "$(dirname "$0")/.."

need_apt=()
# libaravis-dev (+ libusb-1.0-0-dev, which aravis-0.8.pc needs): the MER-502 driver.
# aravis-tools: arv-fake-gv-camera-0.8 for the GigE loopback test; aravis-tools-cli: arv-tool-0.8.
# libclang-dev + clang: bindgen in the v4l crate (the V4L2 DCAM550 backend).
for pkg in pkg-config python3-venv zstd libaravis-dev libusb-1.0-0-dev aravis-tools aravis-tools-cli \
    libclang-dev clang; do
  dpkg -s "$pkg" >/dev/null 2>&1 || need_apt+=("$pkg")
done
if [ ${#need_apt[@]} -gt 0 ]; then
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${need_apt[@]}"
fi

if ! command -v cargo >/dev/null 2>&1; then
  echo "setup: cargo not found; install Rust (rustup) first" >&2
  exit 1
fi
# `setup.sh --build`: only what building and running the daemon needs (the demo).
if [ "${1:-}" = "--build" ]; then
  exit 0
fi
if ! cargo nextest --version >/dev/null 2>&1; then
  cargo install cargo-nextest --locked
fi

# Python side: the dump reader check and the peer comparisons.
if [ ! -x .venv/bin/python ]; then
  python3 -m venv .venv
fi
if ! .venv/bin/python -c "import mcap, mcap_ros2, numpy, iceoryx2, polanalyser, cv2, matplotlib, onnxruntime" >/dev/null 2>&1; then
  .venv/bin/pip install -q --disable-pip-version-check -r scripts/requirements.txt
fi

# Detection (issue 7): torch + ultralytics for training and the parity check
# (scripts/check-yolo-parity.sh), in a venv of their own (large: torch's CUDA wheels).
if [ ! -x .venv-train/bin/python ]; then
  python3 -m venv .venv-train
fi
if ! .venv-train/bin/python -c "import torch, ultralytics, onnx, onnxruntime, mcap_ros2, cv2" >/dev/null 2>&1; then
  .venv-train/bin/pip install -q --disable-pip-version-check -r scripts/requirements-train.txt
fi

# --- Packaging (packaging/check-deb.sh): cargo-deb, built from crates.io source.
# check-deb.sh installs it too when missing; kept here so a fresh machine has it.
if ! cargo deb --version >/dev/null 2>&1; then
  cargo install cargo-deb --locked
fi
