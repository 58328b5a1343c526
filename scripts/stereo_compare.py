#!/usr/bin/env python3
"""Rust stereo (stairsense-recon) vs OpenCV StereoSGBM on the same rectified synth pairs.

For each scene × seed this runs the Rust example `stereo_pairs` (hw-mocks synth
render, rectification, Rust matching of a 600×500 ROI timed in a 2-thread
pool, writes the rectified pair + truth), then OpenCV's StereoSGBM on the very
same rectified images (cropped to the same matching window, 2 threads), and
prints one table: time per pair and the Rust/OpenCV ratio (both measured in
this run), coverage inside the ROI, bad-pixel rates against the synth dense
truth, depth RMSE.

Disparities are on the matching grid (½ of the angle image). ">1px" counts
|d - d_true| > 1 matching px, ">1px full" counts > 0.5 matching px (= 1 px of
the angle image).

usage: .venv/bin/python scripts/stereo_compare.py [--seeds 1 2 3] [--scenes upstairs vplate] [--reps 20]
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

import cv2
import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def build():
    env = dict(os.environ, CARGO_BUILD_JOBS=os.environ.get("CARGO_BUILD_JOBS", "2"))
    subprocess.run(["cargo", "build", "--release", "-q", "-p", "stairsense-recon", "--example", "stereo_pairs"],
                   cwd=ROOT, check=True, env=env)
    return os.path.join(ROOT, "target", "release", "examples", "stereo_pairs")


def metrics(disp, true, mask, f_px, baseline_mm):
    """Coverage and errors inside the ROI mask where the truth exists."""
    region = (mask > 0) & np.isfinite(true) & (true > 0)
    valid = region & np.isfinite(disp) & (disp > 0)
    n_region, n_valid = int(region.sum()), int(valid.sum())
    if n_valid == 0:
        return dict(coverage=0.0, bad1=float("nan"), bad05=float("nan"), rmse_mm=float("nan"), med_mm=float("nan"),
                    n=0)
    err = np.abs(disp[valid] - true[valid])
    z = f_px * baseline_mm / disp[valid]
    zt = f_px * baseline_mm / true[valid]
    dz = z - zt
    return dict(coverage=n_valid / n_region, bad1=float((err > 1.0).mean()), bad05=float((err > 0.5).mean()),
                rmse_mm=float(np.sqrt(np.mean(dz ** 2))), med_mm=float(np.median(np.abs(dz))), n=n_valid)


def run_opencv(meta, left, right, reps):
    """StereoSGBM on the matching window, the right crop widened by the largest disparity."""
    x0, y0, w, h = meta["window"]
    dmin, dmax = meta["min_disp"], meta["max_disp"]
    ndisp = int(np.ceil((dmax - dmin + 1) / 16.0) * 16)
    pad = dmin + ndisp  # OpenCV leaves the first minDisparity + numDisparities columns invalid
    xs = max(0, x0 - pad)
    crop_l = left[y0:y0 + h, xs:x0 + w]
    crop_r = right[y0:y0 + h, xs:x0 + w]
    lo, hi = float(min(crop_l.min(), crop_r.min())), float(max(crop_l.max(), crop_r.max()))
    scale = 255.0 / max(hi - lo, 1e-6)
    l8 = np.clip((crop_l - lo) * scale, 0, 255).astype(np.uint8)
    r8 = np.clip((crop_r - lo) * scale, 0, 255).astype(np.uint8)
    bs = 5
    sgbm = cv2.StereoSGBM_create(minDisparity=dmin, numDisparities=ndisp, blockSize=bs, P1=8 * bs * bs,
                                 P2=32 * bs * bs, disp12MaxDiff=1, uniquenessRatio=5, speckleWindowSize=60,
                                 speckleRange=2, mode=cv2.STEREO_SGBM_MODE_HH)
    d16 = sgbm.compute(l8, r8)
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        d16 = sgbm.compute(l8, r8)
        times.append((time.perf_counter() - t0) * 1e3)
    d = d16.astype(np.float32) / 16.0
    d[d16 < (dmin * 16)] = np.nan
    full = np.full(left.shape, np.nan, np.float32)
    full[y0:y0 + h, xs:x0 + w] = d
    return full, float(np.median(times)), float(np.min(times))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--scenes", nargs="+", default=["upstairs", "vplate"])
    ap.add_argument("--reps", type=int, default=20)
    ap.add_argument("--keep", help="directory to keep the pairs in")
    ap.add_argument("--exe", help="a prebuilt stereo_pairs binary (e.g. an older build, for before/after) instead of building")
    args = ap.parse_args()
    cv2.setNumThreads(2)
    exe = args.exe or build()
    work = args.keep or tempfile.mkdtemp(prefix="stereo_compare_")
    rows = []
    for scene in args.scenes:
        for seed in args.seeds:
            out = os.path.join(work, f"{scene}_{seed}")
            subprocess.run([exe, scene, str(seed), out, str(args.reps)], check=True, stdout=subprocess.DEVNULL)
            meta = json.load(open(os.path.join(out, "meta.json")))
            left = np.load(os.path.join(out, "rect_left.npy"))
            right = np.load(os.path.join(out, "rect_right.npy"))
            true = np.load(os.path.join(out, "true_disp.npy"))
            mask = np.load(os.path.join(out, "roi_mask.npy"))
            rust = np.load(os.path.join(out, "rust_disp.npy"))
            ocv, ocv_med, ocv_min = run_opencv(meta, left, right, args.reps)
            f, b = meta["f_px"], meta["baseline_mm"]
            mr, mo = metrics(rust, true, mask, f, b), metrics(ocv, true, mask, f, b)
            # Rust depth in the left original grid vs the dense truth there.
            zl = np.load(os.path.join(out, "rust_depth_left.npy"))
            zt = np.load(os.path.join(out, "true_depth_left.npy"))
            ok = np.isfinite(zl) & np.isfinite(zt)
            rmse_left = float(np.sqrt(np.mean((zl[ok] - zt[ok]) ** 2))) if ok.any() else float("nan")
            rows.append(dict(scene=scene, seed=seed, rust=mr, ocv=mo, rust_ms=meta["rust_ms_median"],
                             rust_ms_min=meta["rust_ms_min"], rust_cpu=meta["rust_cpu_ms_per_frame"],
                             stages=meta.get("stage_us_median", meta["stage_us_last"]), ocv_ms=ocv_med, ocv_ms_min=ocv_min,
                             rmse_left=rmse_left, cov_left=float(ok.sum() / max(np.isfinite(zt).sum(), 1)),
                             disp=(meta["min_disp"], meta["max_disp"]), window=meta["window"]))
    print(f"pairs in {work}; ROI 600x500 angle-image px, matching at 1/2, 2 threads each, {args.reps} reps, medians")
    hdr = (f"{'scene':9} {'seed':>4} {'disp':>7} | {'ms rust':>7} {'ms cv':>6} {'rust/cv':>7} | "
           f"{'cov rust':>8} {'cov cv':>6} | {'>1px r':>6} {'>1px cv':>7} | {'>1full r':>8} {'>1full cv':>9} | "
           f"{'rmse r':>7} {'rmse cv':>7} | {'med|dz| r':>9} {'cv':>6} | {'left-grid rmse':>14} {'cov':>5}")
    print(hdr)
    print("-" * len(hdr))
    for r in rows:
        a, o = r["rust"], r["ocv"]
        print(f"{r['scene']:9} {r['seed']:>4} {r['disp'][0]:>3}-{r['disp'][1]:<3} | {r['rust_ms']:7.1f} {r['ocv_ms']:6.1f} "
              f"{r['rust_ms'] / r['ocv_ms']:7.2f} | {a['coverage']:8.3f} {o['coverage']:6.3f} | {a['bad1']:6.3f} "
              f"{o['bad1']:7.3f} | {a['bad05']:8.3f} {o['bad05']:9.3f} | {a['rmse_mm']:7.1f} {o['rmse_mm']:7.1f} | "
              f"{a['med_mm']:9.2f} {o['med_mm']:6.2f} | {r['rmse_left']:14.1f} {r['cov_left']:5.3f}")
    print("\nRust per-stage wall time, median over the reps, ms (remap, census+cost, SGM, WTA+LR, speckle, depth+normals), "
          "and Rust process CPU ms per frame:")
    for r in rows:
        st = " ".join(f"{x / 1000:5.1f}" for x in r["stages"])
        print(f"  {r['scene']:9} {r['seed']:>4}: {st} | cpu {r['rust_cpu']:.1f} ms/frame, min wall {r['rust_ms_min']:.1f}, "
              f"cv min wall {r['ocv_ms_min']:.1f}")
    json.dump(rows, open(os.path.join(work, "summary.json"), "w"), indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
