#!/usr/bin/env python3
"""Checkerboard corner accuracy: stairsense's detector against OpenCV on the same renders.

Usage:
  stairsense synth --scene checkerboard --frames 120 --seed 3 -o cb.mcap
  stairsense calibrate cb.mcap -o rig.toml --report calib.json --export-views views
  python scripts/corners_compare.py cb.mcap calib.json views

The truth corners come from the dump's metadata (board poses, the true rig with
distortion); stairsense's corners from the report (`views[k].pol.detected`),
both measured on the views' averaged images that `--export-views` wrote.
OpenCV runs findChessboardCorners + cornerSubPix (window sized to the squares
like stairsense's), and findChessboardCornersSB (CALIB_CB_ACCURACY), on the
same images. OpenCV's corner order is matched to the board by trying the four
rotations and keeping the best, which favours OpenCV.
"""
import json
import sys
import tomllib

import cv2
import numpy as np
from mcap.reader import make_reader


def metadata(path):
    out = {}
    with open(path, "rb") as f:
        for m in make_reader(f).iter_metadata():
            out[m.name] = m.metadata
    rig = tomllib.loads(out["rig"]["toml"])
    scene = json.loads(out["scene"]["json"])
    return rig, scene


def cam(c):
    k = np.array([[c["fx"], 0, c["cx"]], [0, c["fy"], c["cy"]], [0, 0, 1.0]])
    return k, np.array(c["distortion"], dtype=float)


def project(pts, r, t, c):
    k, d = cam(c)
    rv, _ = cv2.Rodrigues(np.asarray(r, dtype=float))
    img, _ = cv2.projectPoints(pts.reshape(-1, 1, 3), rv, np.asarray(t, dtype=float), k, d)
    return img.reshape(-1, 2)


def opencv_corners(img16, cols, rows, spacing_px):
    img8 = cv2.normalize(img16, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    out = {}
    ok, c = cv2.findChessboardCorners(img8, (cols, rows), cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE)
    if ok:
        half = int(np.clip(0.35 * spacing_px, 2, 10))
        crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 100, 1e-4)
        c = cv2.cornerSubPix(img16.astype(np.float32), c, (half, half), (-1, -1), crit)
        out["cornerSubPix"] = c.reshape(-1, 2)
    ok, c = cv2.findChessboardCornersSB(img8, (cols, rows), cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_ACCURACY)
    if ok:
        out["SB"] = c.reshape(-1, 2)
    return out


def best_order(found, truth, cols, rows):
    """OpenCV's row-major grid matched to the truth under the best of four rotations."""
    g = found.reshape(rows, cols, 2)
    cands = [g, g[::-1, ::-1]]
    if cols == rows:
        cands += [np.rot90(g, 1), np.rot90(g, 3)]
    errs = [np.linalg.norm(c.reshape(-1, 2) - truth, axis=1) for c in cands]
    return min(errs, key=lambda e: e.mean())


def main():
    dump, report_path, views_dir = sys.argv[1:4]
    rig, scene = metadata(dump)
    rep = json.load(open(report_path))
    cols, rows = rep["board"]["inner_cols"], rep["board"]["inner_rows"]
    sq = rep["board"]["square_mm"]
    params = scene["params"]["scene"]
    poses = params["board_poses"]
    # Synth board frame: inner corner (i, j) at ((i+1) sq, (j+1) sq, 0).
    ij = [(i, j) for j in range(rows) for i in range(cols)]
    obj = np.array([[(i + 1) * sq, (j + 1) * sq, 0.0] for i, j in ij])
    pft = rig["pol_from_tof"]
    r_pt = np.array(pft["rotation"])
    t_pt = np.array(pft["translation_mm"])
    stats = {}
    print(f"{'view':>4} {'cam':>4} | {'stairsense':>22} | {'OpenCV cornerSubPix':>22} | {'OpenCV SB':>22}")
    for v in rep["views"]:
        first = v["pol_frames"][0]
        pose = next(p for p in poses if p["frames"][0] <= first <= p["frames"][1])
        pfb = pose["pol_from_board"]
        r_pb = np.array(pfb["rotation"])
        t_pb = np.array(pfb["translation_mm"])
        for name, c in (("pol", rig["pol_left"]), ("tof", rig["tof"])):
            if name == "pol":
                r, t = r_pb, t_pb
            else:
                r = r_pt.T @ r_pb
                t = r_pt.T @ (t_pb - t_pt)
            truth = project(obj, r, t, c)
            spacing = np.median(np.linalg.norm(np.diff(truth.reshape(rows, cols, 2), axis=1), axis=2))
            cells = []
            det = v[name]["detected"]
            if det:
                e = np.array([np.hypot(u - truth[j * cols + i][0], w - truth[j * cols + i][1]) for i, j, u, w in det])
                stats.setdefault((name, "stairsense"), []).extend(e)
                cells.append(f"{len(e):3d} {np.sqrt((e**2).mean()):.3f} {e.max():.3f}")
            else:
                cells.append("   not found")
            try:
                img = cv2.imread(f"{views_dir}/view{v['view']:02d}_{name}.png", cv2.IMREAD_UNCHANGED)
            except cv2.error:
                img = None
            found = opencv_corners(img, cols, rows, spacing) if img is not None else {}
            for key in ("cornerSubPix", "SB"):
                if key in found:
                    e = best_order(found[key], truth, cols, rows)
                    stats.setdefault((name, key), []).extend(e)
                    cells.append(f"{len(e):3d} {np.sqrt((e**2).mean()):.3f} {e.max():.3f}")
                else:
                    cells.append("   not found")
            print(f"{v['view']:>4} {name:>4} | " + " | ".join(f"{c:>22}" for c in cells))
    print("\nper camera, against the rendered truth: corners found, gross errors (> 1 px: mislabelled or"
          " wrong saddle), then over the rest RMS, 95th percentile and max, px")
    for name in ("pol", "tof"):
        for key in ("stairsense", "cornerSubPix", "SB"):
            e = np.array(stats.get((name, key), []))
            if len(e):
                ok = e[e <= 1.0]
                print(f"  {name} {key:>12}: {len(e):5d} corners, {len(e) - len(ok):3d} gross, "
                      f"RMS {np.sqrt((ok**2).mean()):.4f}, p95 {np.percentile(ok, 95):.4f}, max {ok.max():.4f}")
            else:
                print(f"  {name} {key:>12}: no corners")


if __name__ == "__main__":
    main()
