#!/usr/bin/env python3
"""The Rust detector (`stairsense detect --json`, the production code path:
superpixel Stokes, fusion MLP, letterbox, ONNX Runtime, threshold, NMS) on
held-out synthetic dumps, against their truth. Frame 0 of each dump.

Box level, as in detection metrics: a detection is a true positive when its
class matches the frame's truth class and IoU with the truth box ≥ 0.5 (each
truth box matched once); precision = TP / detections, recall = TP / truth boxes.
Image level: the frame's verdict (best box's class, or none) against the truth.

Usage: eval_detector.py --stairsense BIN --model M [--fusion-model F] DUMP...
"""
import argparse
import json
import subprocess
from collections import Counter

MIN_BOX = 0.02  # as make_dataset.py: boxes thinner than 2 % of the image are no truth box


def iou(a, b):
    iw = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    ih = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = iw * ih
    area = lambda r: max(0.0, r[2] - r[0]) * max(0.0, r[3] - r[1])
    u = area(a) + area(b) - inter
    return inter / u if u > 0 else 0.0


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--stairsense", required=True)
    ap.add_argument("--model", required=True)
    ap.add_argument("--fusion-model")
    ap.add_argument("--score-threshold", default="0.25")
    ap.add_argument("dumps", nargs="+")
    args = ap.parse_args()
    tp = fp = fn = 0
    verdicts = Counter()
    for d in args.dumps:
        cmd = [args.stairsense, "detect", "--model", args.model, d, "--json", "--score-threshold", args.score_threshold]
        if args.fusion_model:
            cmd += ["--fusion-model", args.fusion_model]
        j = json.loads(subprocess.run(cmd, check=True, capture_output=True, text=True).stdout)
        t = j["truth"]
        label, box = t["label"], t["bbox_px"]
        if box is not None and ((box[2] - box[0]) < MIN_BOX * 1224 or (box[3] - box[1]) < MIN_BOX * 1024):
            box = None
        truth = label if (box is not None and label in ("upstairs", "downstairs")) else "none"
        dets = [x for x in j["detections"] if x["name"] in ("upstairs", "downstairs")]
        pred = dets[0]["name"] if dets else "none"
        verdicts[(truth, pred)] += 1
        matched = False
        for x in dets:
            if truth != "none" and not matched and x["name"] == truth and iou(x["bbox_px"], box) >= 0.5:
                tp += 1
                matched = True
            else:
                fp += 1
        if truth != "none" and not matched:
            fn += 1
    n = sum(verdicts.values())
    correct = sum(v for (t, p), v in verdicts.items() if t == p)
    out = {
        "frames": n,
        "box_precision": tp / (tp + fp) if tp + fp else 0.0,
        "box_recall": tp / (tp + fn) if tp + fn else 0.0,
        "tp": tp, "fp": fp, "fn": fn,
        "image_accuracy": correct / n if n else 0.0,
        "confusion_truth_pred": {f"{t}->{p}": v for (t, p), v in sorted(verdicts.items())},
        "score_threshold": float(args.score_threshold),
    }
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
