#!/usr/bin/env python3
"""Trains the fusion MLP and YOLO11n on a make_dataset.py output, exports both
to ONNX, and measures the detector on the held-out test split.

Stages (each skippable so a run can resume):
 1. fusion: FusionNet (fusion_net.py) trained on the train planes with a contrast
    objective — Sobel edge strength of the fused image inside the stairs box
    against outside, relative to the image's spread; on images without stairs
    edges count as clutter. This is a two-stage stand-in for the paper's
    training (which the paper does not detail): the weights are learnt for
    contrast, then frozen, then YOLO trains on the fused images.
 2. fuse: every split's planes → fused 8-bit PNGs (images/<split>/), YOLO
    labels beside them (labels/<split>/), data.yaml.
 3. yolo: YOLO11n from yolo11n.yaml (random init: nothing is downloaded), imgsz 320.
 4. export: ONNX (opset 17, static shape) of both networks to --models.
 5. eval: the exported detector ONNX on the test split (ultralytics val on
    onnxruntime): precision, recall, mAP50, mAP50-95 → --models/metrics.json.
"""
import argparse
import json
import os
import shutil
import sys
import time
from pathlib import Path

import cv2
import numpy as np

os.environ.setdefault("YOLO_OFFLINE", "1")
# One thread: on a shared, niced machine OpenMP's barrier waits stall on every op when a
# sibling thread is descheduled (measured here: ~2 s per fusion step with 2 threads).
os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parent))

NAMES = {0: "upstairs", 1: "downstairs"}


def load_split(ds, split):
    items = []
    for p in sorted((ds / "planes" / split).glob("*.npz")):
        z = np.load(p)
        lab = (ds / "labels" / split / (p.stem + ".txt")).read_text().split()
        box = None
        if lab:
            c, cx, cy, w, h = map(float, lab[:5])
            box = (cx, cy, w, h)
        items.append((p.stem, z["dop_n"].astype(np.float32), z["intensity_n"].astype(np.float32), box))
    return items


def thumb(a, side):
    return cv2.resize(a, (side, side), interpolation=cv2.INTER_AREA)


def train_fusion(ds, steps, seed):
    import torch
    from fusion_net import THUMB, FusionNet, fuse
    torch.set_num_threads(1)
    torch.manual_seed(seed)
    items = load_split(ds, "train")
    th = torch.tensor(np.stack([np.stack([thumb(d, THUMB), thumb(i, THUMB)]) for _, d, i, _ in items]))
    dop = torch.tensor(np.stack([d for _, d, _, _ in items]))
    inten = torch.tensor(np.stack([i for _, _, i, _ in items]))
    n, h, w = dop.shape
    mask = torch.zeros(n, h, w)
    has = torch.zeros(n)
    for k, (_, _, _, box) in enumerate(items):
        if box:
            cx, cy, bw, bh = box
            x0, x1 = int((cx - bw / 2) * w), int(np.ceil((cx + bw / 2) * w))
            y0, y1 = int((cy - bh / 2) * h), int(np.ceil((cy + bh / 2) * h))
            mask[k, y0:y1, x0:x1] = 1.0
            has[k] = 1.0
    sx = torch.tensor([[-1.0, 0, 1], [-2, 0, 2], [-1, 0, 1]]).view(1, 1, 3, 3) / 8
    sy = sx.transpose(2, 3)
    net = FusionNet()
    opt = torch.optim.Adam(net.parameters(), lr=3e-3)
    for step in range(steps):
        idx = torch.randint(0, n, (32,))
        wts = net(th[idx])
        f = fuse(wts, dop[idx], inten[idx]).unsqueeze(1)
        g = torch.sqrt(torch.nn.functional.conv2d(f, sx) ** 2 + torch.nn.functional.conv2d(f, sy) ** 2 + 1e-8)
        g = g.squeeze(1)
        m = mask[idx][:, 1:-1, 1:-1]
        spread = f.flatten(1).std(1) + 1e-3
        g_in = (g * m).flatten(1).sum(1) / (m.flatten(1).sum(1) + 1)
        g_out = (g * (1 - m)).flatten(1).sum(1) / ((1 - m).flatten(1).sum(1) + 1)
        pos = has[idx]
        contrast = (g_in - g_out) / spread
        clutter = g_out / spread
        loss = -(pos * contrast).mean() + 0.5 * ((1 - pos) * clutter).mean() + ((f.mean() - 0.45) ** 2) * 4
        opt.zero_grad()
        loss.backward()
        opt.step()
        if step % 100 == 0 or step == steps - 1:
            print(f"fusion step {step}: loss {loss.item():.4f}, mean weights {wts.mean(0).tolist()}", flush=True)
    net.eval()
    return net


def export_fusion(net, path):
    import torch
    from fusion_net import THUMB
    dummy = torch.zeros(1, 2, THUMB, THUMB)
    torch.onnx.export(net, dummy, str(path), input_names=["planes"], output_names=["weights"], opset_version=17,
                      dynamo=False)
    import onnx
    m = onnx.load(str(path))
    for k, v in {"stairsense": "fusion", "thumb_px": str(THUMB),
                 "description": "Seed paper Fig. 2 / eq. 2: (DoP_weight, I_weight) from a 64x64 thumbnail"}.items():
        e = m.metadata_props.add()
        e.key, e.value = k, v
    onnx.save(m, str(path))


def fusion_weights(fusion_onnx, d, i):
    import onnxruntime as ort
    from fusion_net import THUMB
    if not hasattr(fusion_weights, "sess"):
        fusion_weights.sess = ort.InferenceSession(str(fusion_onnx), providers=["CPUExecutionProvider"])
    x = np.stack([thumb(d, THUMB), thumb(i, THUMB)])[None].astype(np.float32)
    return fusion_weights.sess.run(None, {"planes": x})[0][0]


def write_images(ds, fusion_onnx, fixed):
    stats = []
    for split in ("train", "val", "test"):
        (ds / "images" / split).mkdir(parents=True, exist_ok=True)
        for stem, d, i, _ in load_split(ds, split):
            w = fixed if fixed is not None else fusion_weights(fusion_onnx, d, i)
            stats.append(w)
            f = np.clip(w[0] * d + w[1] * i, 0.0, 1.0)
            cv2.imwrite(str(ds / "images" / split / f"{stem}.png"), np.round(f * 255).astype(np.uint8))
    (ds / "data.yaml").write_text(
        f"path: {ds.resolve()}\ntrain: images/train\nval: images/val\ntest: images/test\n"
        f"names:\n" + "".join(f"  {k}: {v}\n" for k, v in NAMES.items()))
    s = np.array(stats)
    print(f"fused: weights mean {s.mean(0)}, min {s.min(0)}, max {s.max(0)}")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, required=True, help="make_dataset.py output")
    ap.add_argument("--models", type=Path, required=True, help="where the ONNX models and metrics go")
    ap.add_argument("--epochs", type=int, default=30)
    ap.add_argument("--hours", type=float, default=0.0, help="ultralytics time budget (overrides epochs when > 0)")
    ap.add_argument("--imgsz", type=int, default=320)
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--fusion-steps", type=int, default=300)
    ap.add_argument("--fixed-weights", type=float, nargs=2, metavar=("W_DOP", "W_INT"),
                    help="no fusion MLP: fuse with these fixed weights")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--skip", nargs="*", default=[], choices=["fusion", "fuse", "yolo"])
    ap.add_argument("--name", default="stairs-yolo11n-320")
    args = ap.parse_args()
    args.models.mkdir(parents=True, exist_ok=True)
    fusion_onnx = args.models / "fusion-mlp.onnx"
    t0 = time.time()
    if args.fixed_weights is None and "fusion" not in args.skip:
        net = train_fusion(args.data, args.fusion_steps, args.seed)
        export_fusion(net, fusion_onnx)
        print(f"fusion: {fusion_onnx} ({time.time() - t0:.0f} s)")
    if "fuse" not in args.skip:
        write_images(args.data, fusion_onnx, np.array(args.fixed_weights) if args.fixed_weights else None)
    from ultralytics import YOLO
    run_dir = args.data / "runs"
    best = run_dir / args.name / "weights" / "best.pt"
    if "yolo" not in args.skip:
        model = YOLO("yolo11n.yaml")
        kw = dict(data=str(args.data / "data.yaml"), imgsz=args.imgsz, epochs=args.epochs, batch=args.batch,
                  device="cpu", workers=2, plots=False, amp=False, seed=args.seed, deterministic=True,
                  project=str(run_dir), name=args.name, exist_ok=True, flipud=0.0, fliplr=0.5, verbose=False,
                  # From scratch on a small CPU budget: short warm-up, plain images for the last epochs.
                  warmup_epochs=1.0, close_mosaic=3, cache="ram", patience=1000)
        if args.hours > 0:
            kw["time"] = args.hours
        model.train(**kw)
    t_train = time.time() - t0
    model = YOLO(str(best))
    onnx_path = Path(model.export(format="onnx", imgsz=args.imgsz, opset=17, simplify=False, dynamic=False))
    out = args.models / f"{args.name}.onnx"
    shutil.copy(onnx_path, out)
    # ultralytics writes the dataset's path into the description: no machine paths in a shipped model.
    import onnx
    m = onnx.load(str(out))
    for e in m.metadata_props:
        if e.key == "description":
            e.value = "Ultralytics YOLO11n model trained on synthetic stairsense scenes (training/make_dataset.py)"
    onnx.save(m, str(out))
    val = YOLO(str(out), task="detect").val(data=str(args.data / "data.yaml"), split="test", imgsz=args.imgsz,
                                              batch=1, device="cpu", plots=False, verbose=False,
                                              project=str(run_dir), name="test-eval", exist_ok=True)
    metrics = {
        "model": out.name, "imgsz": args.imgsz, "split": "test (held-out seeds 9000+)",
        "images": len(list((args.data / "images" / "test").glob("*.png"))),
        "precision": float(val.box.mp), "recall": float(val.box.mr),
        "map50": float(val.box.map50), "map50_95": float(val.box.map),
        "per_class_map50": {NAMES[int(c)]: float(val.box.ap50[k]) for k, c in enumerate(val.box.ap_class_index)},
        "train_seconds": round(t_train),
        # No machine paths: the data and model folders are given as placeholders.
        "command": (f"training/train.py --data DATASET --models models --epochs {args.epochs} --hours {args.hours} "
                    f"--imgsz {args.imgsz} --batch {args.batch} --fusion-steps {args.fusion_steps} --seed {args.seed}"),
    }
    (args.models / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    print(json.dumps(metrics, indent=2))


if __name__ == "__main__":
    main()
