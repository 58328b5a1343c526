#!/usr/bin/env bash
# Runs every test: Rust unit/integration/property tests, lints, the Python
# reader against fresh dumps, and a short fuzz smoke run when cargo-fuzz exists.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh

export CARGO_TERM_COLOR=never
cargo fmt --all --check
# unwrap/expect/eprintln are denied in library and binary code, allowed in tests.
cargo clippy --workspace --lib --bins --profile ci -- -D warnings
cargo clippy --workspace --tests --benches --examples --profile ci -- -D warnings \
  -A clippy::unwrap_used -A clippy::expect_used -A clippy::print_stderr
# The Rust detector tests load libonnxruntime from the onnxruntime wheel in .venv.
ORT_DYLIB_PATH=$(ls .venv/lib/python3*/site-packages/onnxruntime/capi/libonnxruntime.so.1.* | head -n 1)
export ORT_DYLIB_PATH
cargo nextest run --workspace --cargo-profile ci --no-fail-fast
cargo test --workspace --doc --profile ci

# A Python consumer decodes dumps the Rust side wrote, and agrees with `inspect`.
bin=target/ci/stairsense
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
for dump in hw-mocks/dumps/*.mcap; do
  "$bin" inspect --json "$dump" > "$tmp/inspect.json"
  .venv/bin/python tests/python/read_dump.py "$dump" "$tmp/inspect.json"
done
"$bin" synth --scene upstairs --frames 3 --right --pixel-format mono12p --seed 11 -o "$tmp/right.mcap"
"$bin" inspect --json "$tmp/right.mcap" > "$tmp/right.json"
.venv/bin/python tests/python/read_dump.py "$tmp/right.mcap" "$tmp/right.json"
echo "python reader: passed"

# Detection (issue 7): the Rust detector's raw output equals onnxruntime-Python's on
# genuine ultralytics YOLO11n exports (320, 640, nms=True, dynamic), within 1e-4.
bash scripts/check-yolo-parity.sh "$bin"

# The service: unit hardening (systemd-analyze), udev rules, and the Debian package.
bash scripts/check-service.sh
STAIRSENSE_DEB_PROFILE=ci bash packaging/check-deb.sh
