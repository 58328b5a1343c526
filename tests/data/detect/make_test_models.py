#!/usr/bin/env python3
"""Writes the tiny ONNX models of tests/detect*.rs (a few hundred bytes each):
models with known constant outputs in both YOLO layouts, and models that are
wrong in one way each. Run from this folder with the onnx package installed:
    python make_test_models.py
"""
import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

NAMES = "{0: 'upstairs', 1: 'downstairs'}"
SIDE = 64
ANCHORS = (SIDE // 8) ** 2 + (SIDE // 16) ** 2 + (SIDE // 32) ** 2  # 84


def model(out_value, meta, in_shape=(1, 3, SIDE, SIDE), name="images", out_name="output0"):
    """A graph whose output is `out_value` (a constant) plus 0·mean(input), so the input is used."""
    inp = helper.make_tensor_value_info(name, TensorProto.FLOAT, list(in_shape))
    out = helper.make_tensor_value_info(out_name, TensorProto.FLOAT, list(out_value.shape))
    nodes = [
        helper.make_node("ReduceMean", [name], ["m"], keepdims=0),
        helper.make_node("Constant", [], ["zero"], value=numpy_helper.from_array(np.zeros((), np.float32))),
        helper.make_node("Mul", ["m", "zero"], ["z"]),
        helper.make_node("Constant", [], ["c"], value=numpy_helper.from_array(out_value.astype(np.float32))),
        helper.make_node("Add", ["c", "z"], [out_name]),
    ]
    g = helper.make_graph(nodes, "test", [inp], [out])
    m = helper.make_model(g, opset_imports=[helper.make_opsetid("", 17)])
    m.ir_version = 8
    for k, v in meta.items():
        e = m.metadata_props.add()
        e.key, e.value = k, v
    onnx.checker.check_model(m)
    return m


def raw_output():
    """[1, 6, 84]: anchor 0 upstairs 0.9 at (32, 32, 20, 20), anchor 1 the same class overlapping at 0.8
    (suppressed), anchor 2 downstairs 0.7 overlapping (kept: other class), anchor 3 below threshold."""
    t = np.zeros((1, 4 + 2, ANCHORS), np.float32)
    for j, (box, up, down) in enumerate([((32, 32, 20, 20), 0.9, 0.05), ((33, 32, 20, 20), 0.8, 0.1),
                                         ((32, 33, 20, 20), 0.1, 0.7), ((10, 10, 4, 4), 0.2, 0.1)]):
        t[0, :4, j] = box
        t[0, 4, j], t[0, 5, j] = up, down
    return t


def nms_output():
    """[1, 3, 6]: x1, y1, x2, y2, score, class; the last row is padding."""
    return np.array([[[8, 16, 40, 48, 0.95, 1], [0, 0, 8, 8, 0.1, 0], [0, 0, 0, 0, 0, 0]]], np.float32)


def main():
    meta = {"names": NAMES, "task": "detect", "imgsz": f"[{SIDE}, {SIDE}]", "stride": "32"}
    onnx.save(model(raw_output(), meta), "raw_const.onnx")
    onnx.save(model(nms_output(), meta), "nms_const.onnx")
    onnx.save(model(raw_output(), {k: v for k, v in meta.items() if k != "names"}), "no_names.onnx")
    onnx.save(model(raw_output(), {**meta, "names": "{0: upstairs}"}), "bad_names.onnx")
    onnx.save(model(raw_output(), {**meta, "task": "segment"}), "segment_task.onnx")
    onnx.save(model(raw_output(), {**meta, "names": "{0: 'a', 1: 'b', 2: 'c'}"}), "class_mismatch.onnx")
    onnx.save(model(raw_output(), meta, in_shape=(1, 1, SIDE, SIDE)), "wrong_input.onnx")
    onnx.save(model(np.zeros((1, 10), np.float32), meta), "not_yolo.onnx")
    with open("truncated.onnx", "wb") as f:
        f.write(model(raw_output(), meta).SerializeToString()[:40])


if __name__ == "__main__":
    main()
