"""Tiny real ONNX models for detector tests: an ``images`` input and an output that is a known tensor.

The output is ``const + 0 * mean(images)``, so the graph really consumes its input (onnxruntime runs it
end to end) while the values are exactly the ones a test wrote.
"""
from __future__ import annotations

from pathlib import Path
from typing import Mapping, Optional

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper


def constant_output_model(path: Path, output: np.ndarray, input_hw: tuple[int, int] = (64, 64),
                          metadata: Optional[Mapping[str, str]] = None, dynamic_input: bool = False) -> Path:
    """Write an ONNX model whose single output ``output`` equals ``output`` (float32) for any input.

    ``dynamic_input`` declares the input as [1, 3, "height", "width"] (the size then comes from config).
    """
    h, w = ("height", "width") if dynamic_input else input_hw
    images = helper.make_tensor_value_info("images", TensorProto.FLOAT, [1, 3, h, w])
    out = helper.make_tensor_value_info("output", TensorProto.FLOAT, list(output.shape))
    nodes = [
        helper.make_node("ReduceMean", ["images"], ["mean"], keepdims=0),
        helper.make_node("Mul", ["mean", "zero"], ["nothing"]),
        helper.make_node("Add", ["table", "nothing"], ["output"]),
    ]
    inits = [numpy_helper.from_array(np.asarray(output, dtype=np.float32), "table"),
             numpy_helper.from_array(np.zeros((), dtype=np.float32), "zero")]
    graph = helper.make_graph(nodes, "constant_head", [images], [out], initializer=inits)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)], producer_name="deepspatial-test")
    model.ir_version = 8
    for k, v in (metadata or {}).items():
        entry = model.metadata_props.add()
        entry.key, entry.value = k, v
    onnx.checker.check_model(model)
    path.write_bytes(model.SerializeToString())
    return path


def yolox_cells(input_hw: tuple[int, int], strides: tuple[int, ...] = (8, 16, 32)) -> list[tuple[int, int, int]]:
    """(stride, gx, gy) of every row of a YOLOX raw output, in row order."""
    h, w = input_hw
    return [(s, gx, gy) for s in strides for gy in range(h // s) for gx in range(w // s)]


def yolox_row(cells, stride: int, box_cxcywh, obj: float, class_scores, num_classes: int):
    """(row index, row values) that make a YOLOX raw output decode to ``box_cxcywh`` at ``stride``."""
    cx, cy, bw, bh = box_cxcywh
    gx, gy = int(cx // stride), int(cy // stride)
    idx = cells.index((stride, gx, gy))
    row = np.zeros(5 + num_classes, dtype=np.float64)
    row[0:4] = (cx / stride - gx, cy / stride - gy, np.log(bw / stride), np.log(bh / stride))
    row[4] = obj
    for c, s in class_scores.items():
        row[5 + c] = s
    return idx, row
