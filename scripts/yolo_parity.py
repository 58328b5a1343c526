#!/usr/bin/env python3
"""Parity of the Rust detector with onnxruntime-Python on genuine ultralytics exports.

Exports YOLO11n from yolo11n.yaml (random weights: nothing is downloaded) at
320 and 640, with nms=True and with dynamic=True; runs `stairsense detect --raw-out` on a dump
frame; feeds the input tensor the Rust side built to onnxruntime-Python and
compares the raw output tensors (max abs diff must be ≤ 1e-4). Also checks the
Rust preprocessing (superpixel Stokes, normalisation, area resampling, eq. 2
with the fixed weights, letterbox) against training/polar_planes.py, which made
the training images.

Usage: yolo_parity.py --stairsense BIN --dump DUMP --work DIR
"""
import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

os.environ.setdefault("YOLO_OFFLINE", "1")
ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "training"))

TOL_OUTPUT = 1e-4
TOL_PREPROCESS = 2e-3


def export(work: Path, imgsz: int, nms: bool, dynamic: bool) -> Path:
    from ultralytics import YOLO
    cwd = os.getcwd()
    os.chdir(work)
    try:
        model = YOLO("yolo11n.yaml")
        p = Path(model.export(format="onnx", imgsz=imgsz, opset=17, simplify=False, nms=nms,
                                  dynamic=dynamic)).resolve()
    finally:
        os.chdir(cwd)
    out = work / f"yolo11n-{imgsz}{'-nms' if nms else ''}{'-dynamic' if dynamic else ''}.onnx"
    p.rename(out)
    return out


def python_preprocess(dump: str, imgsz: int, weights):
    """The training-side input tensor for frame 0 of `dump`."""
    from polar_planes import detector_planes, iter_pol_frames
    _, inten, dop, _, _ = next(iter_pol_frames(dump))
    d, i = detector_planes(inten, dop, imgsz)
    fused = np.clip(weights[0] * d + weights[1] * i, 0.0, 1.0)
    x = np.full((imgsz, imgsz), 114.0 / 255.0, np.float32)
    ch, cw = fused.shape
    top, left = (imgsz - ch) // 2, (imgsz - cw) // 2
    x[top:top + ch, left:left + cw] = fused
    return np.broadcast_to(x, (1, 3, imgsz, imgsz))


def ort_library() -> str:
    """The libonnxruntime.so of the onnxruntime wheel that this Python imports."""
    import onnxruntime
    capi = Path(onnxruntime.__file__).parent / "capi"
    libs = sorted(p for p in capi.glob("libonnxruntime.so.*") if "providers" not in p.name)
    if not libs:
        sys.exit(f"yolo parity: no libonnxruntime.so.* in {capi}")
    return str(libs[-1])


def fusion_parity(args, model: Path) -> bool:
    """The fusion MLP's weights (Rust: thumbnails it built; Python: thumbnails of
    training/polar_planes.py) and the fused input they give."""
    import cv2
    import onnxruntime as ort
    from polar_planes import detector_planes, iter_pol_frames
    raw = args.work / "raw-fusion"
    out = subprocess.run([args.stairsense, "detect", "--model", str(model), "--fusion-model", args.fusion_model,
                          args.dump, "--raw-out", str(raw), "--json"], capture_output=True, text=True)
    if out.returncode != 0:
        print(f"fusion parity: FAIL: stairsense detect exited {out.returncode}: {out.stderr.strip()}")
        return False
    w_rust = json.loads(out.stdout)["weights"]
    _, inten, dop, _, _ = next(iter_pol_frames(args.dump))
    d, i = detector_planes(inten, dop, 320)
    th = np.stack([cv2.resize(a, (64, 64), interpolation=cv2.INTER_AREA) for a in (d, i)])[None].astype(np.float32)
    sess = ort.InferenceSession(args.fusion_model, providers=["CPUExecutionProvider"])
    w_py = sess.run(None, {sess.get_inputs()[0].name: th})[0][0]
    wdiff = max(abs(w_rust["dop"] - float(w_py[0])), abs(w_rust["intensity"] - float(w_py[1])))
    x_py = python_preprocess(args.dump, 320, (float(w_py[0]), float(w_py[1])))
    xdiff = float(np.abs(x_py - np.load(raw / "input.npy")).max())
    ok = wdiff <= TOL_OUTPUT and xdiff <= TOL_PREPROCESS
    print(f"parity fusion MLP: weights Rust ({w_rust['dop']:.6f}, {w_rust['intensity']:.6f}) vs Python "
          f"({w_py[0]:.6f}, {w_py[1]:.6f}), max diff {wdiff:.3g} (≤ {TOL_OUTPUT}); fused input max diff {xdiff:.3g} "
          f"(≤ {TOL_PREPROCESS}): {'ok' if ok else 'FAIL'}")
    return ok


def main():
    os.environ.setdefault("ORT_DYLIB_PATH", ort_library())
    ap = argparse.ArgumentParser()
    ap.add_argument("--stairsense", required=True)
    ap.add_argument("--dump", required=True)
    ap.add_argument("--work", type=Path, required=True)
    ap.add_argument("--fusion-model", help="also check the fusion MLP's weights against onnxruntime-Python")
    args = ap.parse_args()
    import onnxruntime as ort
    args.work.mkdir(parents=True, exist_ok=True)
    failed = False
    for imgsz, nms, dynamic in [(320, False, False), (640, False, False), (320, True, False), (320, False, True)]:
        model = export(args.work, imgsz, nms, dynamic)
        raw = args.work / f"raw-{model.stem}"
        out = subprocess.run([args.stairsense, "detect", "--model", str(model), args.dump, "--raw-out", str(raw),
                              "--json", "--score-threshold", "0.5"], capture_output=True, text=True)
        if out.returncode != 0:
            print(f"parity {model.name}: FAIL: stairsense detect exited {out.returncode}: {out.stderr.strip()}")
            failed = True
            continue
        info = json.loads(out.stdout)
        x = np.load(raw / "input.npy")
        y_rust = np.load(raw / "output.npy")
        so = ort.SessionOptions()
        so.intra_op_num_threads = 1
        sess = ort.InferenceSession(str(model), so, providers=["CPUExecutionProvider"])
        y_py = sess.run(None, {sess.get_inputs()[0].name: x})[0]
        if y_py.shape != y_rust.shape:
            print(f"parity {model.name}: FAIL shape {y_rust.shape} (Rust) vs {y_py.shape} (Python)")
            failed = True
            continue
        diff = float(np.abs(y_py - y_rust).max())
        ok = diff <= TOL_OUTPUT
        failed |= not ok
        print(f"parity {model.name}: output {tuple(y_py.shape)}, layout {info['layout']}, "
              f"max |Rust - Python| = {diff:.3g} (≤ {TOL_OUTPUT}: {'ok' if ok else 'FAIL'})")
        if not nms and not dynamic:
            w = info["weights"]
            x_py = python_preprocess(args.dump, imgsz, (w["dop"], w["intensity"]))
            pdiff = float(np.abs(x_py - x).max())
            ok = pdiff <= TOL_PREPROCESS
            failed |= not ok
            print(f"preprocess {imgsz}: max |Rust - training/polar_planes.py| = {pdiff:.3g} "
                  f"(≤ {TOL_PREPROCESS}: {'ok' if ok else 'FAIL'})")
    if args.fusion_model:
        failed |= not fusion_parity(args, export(args.work, 320, False, False))
    print("yolo parity:", "FAILED" if failed else "passed")
    sys.exit(1 if failed else 0)


if __name__ == "__main__":
    main()
