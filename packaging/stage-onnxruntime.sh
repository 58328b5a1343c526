#!/usr/bin/env bash
# Copies libonnxruntime.so out of the PyPI onnxruntime wheel (installed in
# .venv by scripts/setup.sh, pinned in scripts/requirements.txt) to
# target/onnxruntime/, where the .deb's asset list takes it from
# (usr/lib/stairsense/libonnxruntime.so; the detector's default runtime path).
# The wheel's library needs no Python at run time. Nothing is downloaded here.
set -euo pipefail
cd "$(dirname "$0")/.."
py=${ONNXRUNTIME_PYTHON:-.venv/bin/python}
[ -x "$py" ] || { echo "stage-onnxruntime: $py not found: run scripts/setup.sh" >&2; exit 1; }
lib=$("$py" - <<'PY'
import pathlib, onnxruntime
capi = pathlib.Path(onnxruntime.__file__).parent / "capi"
libs = sorted(p for p in capi.glob("libonnxruntime.so.*") if "providers" not in p.name)
print(libs[-1] if libs else "")
PY
)
[ -n "$lib" ] || { echo "stage-onnxruntime: the onnxruntime wheel has no libonnxruntime.so.*" >&2; exit 1; }
mkdir -p target/onnxruntime
cp -f "$lib" target/onnxruntime/libonnxruntime.so
basename "$lib" > target/onnxruntime/VERSION
