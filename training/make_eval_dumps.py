#!/usr/bin/env python3
"""Held-out dumps for the verdict evaluation (`stairsense eval-detect`):
N synthetic dumps of 3 polarization frames (so Algorithm 1 has a front and a
back frame; the TOF runs at half the rate), seeds 9500+ — disjoint from the
training (1000+), validation (3000+) and detector test (9000+) seeds. Same
scene mix and distance ranges as make_dataset.py.

Usage: make_eval_dumps.py --out DIR --stairsense BIN [--n 60]
"""
import argparse
import random
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from make_dataset import SCENES  # noqa: E402

SEED_BASE = 9500


def render(args, k):
    rng = random.Random(SEED_BASE * 7919 + k)
    r, acc = rng.random(), 0.0
    for scene, weight, (lo, hi) in SCENES:
        acc += weight
        if r <= acc:
            break
    seed = SEED_BASE + k
    out = args.out / f"{scene}_{seed}.mcap"
    if not out.exists():
        subprocess.run(["nice", "-n", "19", args.stairsense, "synth", "--scene", scene, "--frames", "3", "--seed",
                        str(seed), "--distance-m", f"{rng.uniform(lo, hi):.3f}", "--dense-every", "0", "-o",
                        str(out)], check=True, stdout=subprocess.DEVNULL)
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--stairsense", default="stairsense")
    ap.add_argument("--n", type=int, default=60)
    ap.add_argument("--workers", type=int, default=1)
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    with ThreadPoolExecutor(args.workers) as pool:
        for p in pool.map(lambda k: render(args, k), range(args.n)):
            print(p.name, flush=True)


if __name__ == "__main__":
    main()
