#!/usr/bin/env python3
"""Builds the detector's dataset: normalised DoP/intensity planes and YOLO labels.

Synthetic scenes are rendered with `stairsense synth` (labels from the dumps'
/truth/frame bbox_px: upstairs and curb → class 0 `upstairs`, downstairs →
class 1 `downstairs`; flat, wall and ramp are negatives). User captures are
dumps given with --capture DUMP=LABEL_DIR, where LABEL_DIR holds YOLO label files
named frame%06d.txt by pol_left frame index (a dump with truth needs no labels).

Splits are by seed and never overlap: train seeds 1000+, val 3000+, test 9000+
(held out: never used for training or model selection; evaluate.py reads them).

Output (OUT/): planes/<split>/<name>.npz (dop_n, intensity_n at the letterbox
content size, float16), labels/<split>/<name>.txt, and the test dumps in
dumps/test/ for the combined-verdict evaluation. fuse.py turns the planes into images.
"""
import argparse
import os
import random
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from polar_planes import detector_planes, iter_pol_frames  # noqa: E402

CLASSES = {"upstairs": 0, "downstairs": 1}
# Scene mix and start-distance range (m) per scene.
SCENES = [("upstairs", 0.30, (0.8, 4.0)), ("downstairs", 0.30, (0.8, 3.5)), ("curb", 0.10, (0.8, 4.0)),
          ("flat", 0.10, (1.0, 4.0)), ("wall", 0.10, (1.0, 4.0)), ("ramp", 0.10, (1.0, 4.0))]
SPLIT_SEED_BASE = {"train": 1000, "val": 3000, "test": 9000}
MIN_BOX = 0.02  # boxes thinner than 2 % of the image are dropped (barely visible stairs)


def yolo_lines(truth, full_w, full_h):
    """YOLO label lines from a frame's truth (bbox_px is in full-resolution edge coordinates)."""
    if truth is None or truth.get("bbox_px") is None:
        return []
    cls = CLASSES.get(truth["label"])
    if cls is None:
        return []
    x0, y0, x1, y1 = truth["bbox_px"]
    nx0, nx1 = [min(max((v + 0.5) / full_w, 0.0), 1.0) for v in (x0, x1)]
    ny0, ny1 = [min(max((v + 0.5) / full_h, 0.0), 1.0) for v in (y0, y1)]
    w, h = nx1 - nx0, ny1 - ny0
    if w < MIN_BOX or h < MIN_BOX:
        return []
    return [f"{cls} {(nx0 + nx1) / 2:.6f} {(ny0 + ny1) / 2:.6f} {w:.6f} {h:.6f}"]


def write_sample(out, split, name, dop_n, int_n, lines):
    (out / "planes" / split).mkdir(parents=True, exist_ok=True)
    (out / "labels" / split).mkdir(parents=True, exist_ok=True)
    np.savez_compressed(out / "planes" / split / f"{name}.npz",
                        dop_n=dop_n.astype(np.float16), intensity_n=int_n.astype(np.float16))
    (out / "labels" / split / f"{name}.txt").write_text("".join(line + "\n" for line in lines))


def render_one(args, split, k):
    rng = random.Random(SPLIT_SEED_BASE[split] * 7919 + k)
    r = rng.random()
    acc = 0.0
    for scene, weight, (lo, hi) in SCENES:
        acc += weight
        if r <= acc:
            break
    seed = SPLIT_SEED_BASE[split] + k
    dist = rng.uniform(lo, hi)
    fmt = "mono12" if rng.random() < 0.3 else "mono8"
    dump_dir = args.out / "dumps" / split
    dump_dir.mkdir(parents=True, exist_ok=True)
    dump = dump_dir / f"{scene}_{seed}.mcap"
    if (args.out / "planes" / split / f"{scene}_{seed}_f{args.frames - 1}.npz").exists() and not dump.exists():
        return args.frames  # done in an earlier run
    if not dump.exists():
        cmd = ["nice", "-n", "19", args.stairsense, "synth", "--scene", scene, "--frames", str(args.frames),
               "--seed", str(seed), "--distance-m", f"{dist:.3f}", "--pixel-format", fmt,
               "--dense-every", "0", "-o", str(dump)]
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    n = 0
    for idx, inten, dop, truth, (fw, fh) in iter_pol_frames(str(dump)):
        dop_n, int_n = detector_planes(inten, dop, args.imgsz)
        write_sample(args.out, split, f"{scene}_{seed}_f{idx}", dop_n, int_n, yolo_lines(truth, fw, fh))
        n += 1
    if split != "test" and not args.keep_dumps:
        dump.unlink()
    return n


def add_capture(args, spec):
    dump, _, label_dir = spec.partition("=")
    stem = Path(dump).stem
    n = 0
    for idx, inten, dop, truth, (fw, fh) in iter_pol_frames(dump):
        lines = yolo_lines(truth, fw, fh)
        if truth is None:
            lf = Path(label_dir) / f"frame{idx:06d}.txt" if label_dir else None
            if lf is None or not lf.exists():
                continue  # unlabelled frame: not used
            lines = [ln.strip() for ln in lf.read_text().splitlines() if ln.strip()]
        dop_n, int_n = detector_planes(inten, dop, args.imgsz)
        write_sample(args.out, "train", f"capture_{stem}_f{idx}", dop_n, int_n, lines)
        n += 1
    return n


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--stairsense", default="stairsense", help="the stairsense binary (for synth)")
    ap.add_argument("--train", type=int, default=420, help="synthetic training dumps")
    ap.add_argument("--val", type=int, default=60)
    ap.add_argument("--test", type=int, default=120, help="held-out synthetic dumps")
    ap.add_argument("--frames", type=int, default=1, help="pol frames per dump")
    ap.add_argument("--imgsz", type=int, default=320, help="detector input side")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--keep-dumps", action="store_true", help="keep train/val dumps (test dumps are always kept)")
    ap.add_argument("--capture", action="append", default=[], metavar="DUMP[=LABEL_DIR]",
                    help="a user polarization capture, added to the training split")
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    jobs = [(s, k) for s, n in (("train", args.train), ("val", args.val), ("test", args.test)) for k in range(n)]
    done = 0
    with ThreadPoolExecutor(args.workers) as pool:
        for n in pool.map(lambda j: render_one(args, *j), jobs):
            done += 1
            if done % 20 == 0:
                print(f"make_dataset: {done}/{len(jobs)} dumps", flush=True)
    for spec in args.capture:
        print(f"make_dataset: capture {spec}: {add_capture(args, spec)} labelled frames")
    for split in ("train", "val", "test"):
        d = args.out / "labels" / split
        files = list(d.glob("*.txt")) if d.exists() else []
        pos = sum(1 for f in files if f.read_text().strip())
        print(f"make_dataset: {split}: {len(files)} images, {pos} with stairs")


if __name__ == "__main__":
    main()
