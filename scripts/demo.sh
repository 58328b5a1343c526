#!/usr/bin/env bash
# The main job on a fresh machine: installs the build's system packages
# (libaravis, libclang; scripts/setup.sh --build), then replays the committed
# upstairs dump through the whole daemon (acquisition → pairing → polarization
# → depth stairs → iceoryx2 publishing) and prints what it found. The dump is
# 0.1 s long (3 frames, to keep the repository small), so it is played five
# times over: the stability filter needs 3 TOF frames before it gives a
# verdict. Extra arguments go to `stairsense replay` (e.g. --fast, --report out.json).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh --build
exec cargo run --release -- replay hw-mocks/dumps/upstairs.mcap --loop --max-frames 35 "$@"
