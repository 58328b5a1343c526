#!/usr/bin/env python3
"""The detector's speed next to onnxruntime-Python, in one run, on the same
model and input, one thread each (issue 7, docs/PERFORMANCE.md).

For each model: `stairsense bench detect --json` (the whole frame: fusion +
letterbox + inference + post-processing, and its parts), then onnxruntime's
Python API on the very input tensor the Rust side built (`detect --raw-out`),
with the same session settings (1 intra-op thread, no spinning, all graph
optimisations). Ratio = Rust inference / Python inference.

Usage: detect_bench.py --stairsense BIN --dump DUMP [--iterations N] MODEL...
"""
import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def ort_library():
    import onnxruntime
    capi = Path(onnxruntime.__file__).parent / "capi"
    libs = sorted(p for p in capi.glob("libonnxruntime.so.*") if "providers" not in p.name)
    return str(libs[-1])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--stairsense", required=True)
    ap.add_argument("--dump", required=True)
    ap.add_argument("--iterations", type=int, default=50)
    ap.add_argument("--fusion-model")
    ap.add_argument("models", nargs="+")
    args = ap.parse_args()
    os.environ.setdefault("ORT_DYLIB_PATH", ort_library())
    import onnxruntime as ort
    rows = []
    for m in args.models:
        fusion = ["--fusion-model", args.fusion_model] if args.fusion_model else []
        out = subprocess.run([args.stairsense, "bench", "detect", "--model", m, args.dump, "--json",
                              "--iterations", str(args.iterations), *fusion], check=True, capture_output=True,
                             text=True)
        rust = json.loads(out.stdout)
        with tempfile.TemporaryDirectory() as d:
            subprocess.run([args.stairsense, "detect", "--model", m, args.dump, "--raw-out", d, *fusion],
                           check=True, capture_output=True)
            x = np.load(Path(d) / "input.npy")
        so = ort.SessionOptions()
        so.intra_op_num_threads = 1
        so.inter_op_num_threads = 1
        so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        so.add_session_config_entry("session.intra_op.allow_spinning", "0")
        sess = ort.InferenceSession(m, so, providers=["CPUExecutionProvider"])
        name = sess.get_inputs()[0].name
        for _ in range(3):
            sess.run(None, {name: x})
        times = []
        for _ in range(args.iterations):
            t = time.perf_counter()
            sess.run(None, {name: x})
            times.append((time.perf_counter() - t) * 1e3)
        py = statistics.median(times)
        r_inf = rust["median_parts_ms"]["inference"]
        rows.append({"model": Path(m).name, "input": rust["input"], "rust_frame_ms": rust["median_ms"],
                     "rust_parts_ms": rust["median_parts_ms"], "rust_inference_ms": r_inf,
                     "python_inference_ms": py, "ratio_rust_over_python": r_inf / py})
        print(f"{Path(m).name} {rust['input'][0]}x{rust['input'][1]}: Rust frame {rust['median_ms']:.2f} ms "
              f"(fusion+letterbox {rust['median_parts_ms']['preprocess'] + rust['median_parts_ms']['fusion']:.2f}, "
              f"inference {r_inf:.2f}, post {rust['median_parts_ms']['postprocess']:.2f}); "
              f"onnxruntime-Python inference {py:.2f} ms; ratio {r_inf / py:.3f}", flush=True)
    print(json.dumps(rows, indent=2))


if __name__ == "__main__":
    sys.exit(main())
