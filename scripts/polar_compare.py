#!/usr/bin/env python3
"""Side-by-side, in one run on the same frame: polanalyser 3.0's full chain
(demosaicing COLOR_PolarMono + calcStokes + cvtStokesToDoLP/AoLP/Intensity),
a numpy memcpy of the same bytes, and the Rust chains (stairsense bench polar,
or examples/polar_bench until the CLI has it). Then checks numerically that
the Rust bilinear output equals polanalyser's.

usage: scripts/polar_compare.py [FRAME.png] [--iters N] [--threads N] [--rounds N]
default frame: ../shared/data/imx250mzr/camera_IMX250MZR.png relative to the repo root.
"""
import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DEFAULT = os.path.join(REPO, "..", "shared", "data", "imx250mzr", "camera_IMX250MZR.png")


def timeit(fn, iters):
    ts = []
    for _ in range(iters):
        t = time.perf_counter()
        fn()
        ts.append((time.perf_counter() - t) * 1e3)
    return statistics.median(ts), min(ts)


def polanalyser_chain(pa, raw):
    imgs = pa.demosaicing(raw, pa.COLOR_PolarMono)
    st = pa.calcStokes(imgs, np.deg2rad([0, 45, 90, 135]))
    return imgs, st, pa.cvtStokesToDoLP(st), pa.cvtStokesToAoLP(st), pa.cvtStokesToIntensity(st)


def cargo(args, what):
    out = subprocess.run(["cargo", "run", "--release", "-q"] + args, cwd=REPO, capture_output=True, text=True)
    if out.returncode != 0:
        return None, out.stderr
    text = out.stdout.strip()
    # The CLI pretty-prints; the example prints one line after other output.
    for cand in (text, text[text.find("{"):] if "{" in text else "", (text.splitlines() or [""])[-1]):
        try:
            return json.loads(cand), None
        except ValueError:
            continue
    return None, f"{what}: no JSON report in its output"


def rust_bench(frame, iters, threads):
    """The CLI (`stairsense bench polar FILE --json`) when it has the command,
    else examples/polar_bench. Both call stairsense::polar::run_polar_bench."""
    rep, err = cargo(["--", "bench", "polar", frame, "--json", "--iterations", str(iters)], "CLI")
    if rep is not None and threads == 0:
        return rep, "stairsense bench polar"
    extra = ["--threads", str(threads)] if threads else []
    rep, err2 = cargo(["--example", "polar_bench", "--", frame, "--json", "--iters", str(iters)] + extra, "example")
    if rep is None:
        sys.exit(f"Rust bench failed:\n{err}\n{err2}")
    return rep, "examples/polar_bench"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("frame", nargs="?", default=DEFAULT)
    ap.add_argument("--iters", type=int, default=10)
    ap.add_argument("--threads", type=int, default=0)
    ap.add_argument("--rounds", type=int, default=3)
    a = ap.parse_args()
    import cv2
    import polanalyser as pa

    frame = os.path.abspath(a.frame)
    raw = cv2.imread(frame, cv2.IMREAD_UNCHANGED)
    if raw is None or raw.ndim != 2:
        sys.exit(f"{frame}: not a single-channel raw mosaic")
    h, w = raw.shape
    print(f"frame {frame}: {w}x{h} {raw.dtype}")

    # Interleaved rounds (polanalyser, Rust, ...) so both see the same machine
    # state; the round with the median speed-up is reported, all are listed.
    dem_ms, _ = timeit(lambda: pa.demosaicing(raw, pa.COLOR_PolarMono), a.iters)
    rounds = []
    for _ in range(a.rounds):
        pa_ms, _ = timeit(lambda: polanalyser_chain(pa, raw), a.iters)
        rep, source = rust_bench(frame, max(a.iters, 20), a.threads)
        bil = [c for c in rep["chains"] if c["chain"] == "bilinear" and c["threads"] == 1]
        rounds.append((pa_ms / bil[0]["ms_median"] if bil else 0.0, pa_ms, rep, source))
    rounds.sort(key=lambda r: r[0])
    speedup, pa_ms, rep, source = rounds[len(rounds) // 2]

    with tempfile.TemporaryDirectory() as tmp:
        dump, err = cargo(["--example", "polar_bench", "--", frame, "--json", "--iters", "1", "--no-newton", "--dump", tmp], "dump")
        if dump is None:
            sys.exit(f"examples/polar_bench --dump failed:\n{err}")

        print(f"\nRust timings from {source} (SIMD {rep['simd']}); polanalyser median of {a.iters} per round")
        print("bilinear 1-thread speed-up per round: " + ", ".join(f"{r[0]:.1f}x (pa {r[1]:.0f} ms)" for r in rounds))
        print(f"median round: polanalyser full chain {pa_ms:.2f} ms; its demosaicing alone {dem_ms:.2f} ms")
        print(f"{'chain':<11} {'thr':>3} {'rust ms':>9} {'x faster':>9} {'floor ms':>9} {'np copy':>9} {'x floor':>8} {'x np':>6}")
        for c in rep["chains"]:
            nbytes = (c["bytes_read"] + c["bytes_written"] + 1) // 2
            src = np.ones(nbytes, np.uint8)
            dst = np.empty_like(src)
            np_ms, _ = timeit(lambda: np.copyto(dst, src), a.iters)
            print(f"{c['chain']:<11} {c['threads']:>3} {c['ms_median']:9.3f} {pa_ms / c['ms_median']:9.1f} "
                  f"{c['floor_ms']:9.3f} {np_ms:9.3f} {c['ratio_to_floor']:8.2f} {c['ms_median'] / np_ms:6.2f}")
        print(f"\nbilinear, 1 thread, vs polanalyser: {speedup:.1f}x faster (target >= 25x): {'PASS' if speedup >= 25 else 'MISS'}")
        sp1 = [c for c in rep["chains"] if c["chain"] == "superpixel" and c["threads"] == 1]
        if sp1:
            print(f"superpixel, 1 thread: {sp1[0]['ms_median']:.3f} ms (target <= 3 ms): {'PASS' if sp1[0]['ms_median'] <= 3 else 'MISS'}")

        imgs, st, dolp, aolp, inten = polanalyser_chain(pa, raw)
        ld = lambda n: np.load(os.path.join(tmp, f"bilinear_{n}.npy"))
        print("\nnumerical agreement, Rust bilinear vs polanalyser:")
        for k, deg in enumerate([0, 45, 90, 135]):
            print(f"  I{deg:<3} max |diff| = {np.abs(ld(f'i{deg}') - imgs[k].astype(np.float32)).max():.3g}")
        ok = np.isfinite(dolp)
        print(f"  DoP  max |diff| = {np.abs(ld('dop')[ok] - np.clip(dolp[ok], 0, 1)).max():.3g}  ({(~ok).sum()} px where polanalyser's DoP is NaN)")
        hyp = np.hypot(st[..., 1], st[..., 2])
        d = np.abs(ld("aop") - aolp)
        d = np.minimum(d, np.pi - d)
        m = hyp >= 0.5
        print(f"  AoP  max |diff| = {d[m].max():.3g} rad where |(s1,s2)| >= 0.5 (elsewhere AoP is undefined: "
              f"polanalyser's pinv leaves ~1e-15 residues there); {(~m).sum()} px undefined")
        print(f"  intensity: Rust s0/2 vs polanalyser s0: max |2*rust - pa| = {np.abs(2 * ld('intensity') - inten).max():.3g}")


if __name__ == "__main__":
    main()
