"""``deepspatial model quantize``: an int8 copy of the detector, calibrated on real photos.

Static quantization with ``onnxruntime.quantization`` (QDQ, per-channel int8 weights, uint8 activations),
calibrated on the detection-quality set (``sim.bench.photo_set``: the photos scikit-image ships, letterboxed
exactly as the detector feeds them). The model is first raised to opset 13 (per-channel scales need it)
and its input declared at the chosen size. The head's last convolutions (box, objectness and class
logits) stay float: their ranges are what an int8 model gets most wrong. Measured results (recall of
the FP32 model's boxes and cost) are in the README; on this project's 2-core AVX2 machine it is not the
default.
"""
from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from perception.detector import Detector, letterbox

OPSET = 13


class _Photos:
    """onnxruntime's CalibrationDataReader: the quality set as network inputs, one at a time."""

    def __init__(self, detector: Detector) -> None:
        from sim.bench.photo_set import quality_set

        pre = detector.decoder.preprocess
        self._items = iter([{detector.input_name: letterbox(img.rgb, detector.input_hw, pre,
                                                             flip_channels=pre.bgr)[0]}
                            for img in quality_set()])

    def get_next(self):
        return next(self._items, None)


def head_convolutions(model) -> list[str]:
    """Names of the convolutions whose outputs go (through at most a Sigmoid) into a Concat of the head."""
    producer = {out: node for node in model.graph.node for out in node.output}
    names = set()
    for node in model.graph.node:
        if node.op_type != "Concat":
            continue
        for name in node.input:
            p = producer.get(name)
            if p is not None and p.op_type == "Sigmoid":
                p = producer.get(p.input[0])
            if p is not None and p.op_type == "Conv":
                names.add(p.name)
    return sorted(names)


def quantize(src: str | Path, dest: str | Path, input_size: int = 416, input_aspect: float = 1.0) -> Path:
    """Write the int8 model of ``src`` at ``input_size`` (height / width ``input_aspect``) to ``dest``."""
    import onnx
    from onnx import version_converter
    from onnxruntime.quantization import CalibrationDataReader, QuantFormat, QuantType, quantize_static

    from perception.detector import redeclare_input

    detector = Detector(src, input_size=input_size, input_aspect=input_aspect, intra_op_threads=1)
    model = onnx.load_from_string(redeclare_input(Path(src), detector.input_hw))
    if model.opset_import[0].version < OPSET:
        model = version_converter.convert_version(model, OPSET)
    reader = _Photos(detector)
    CalibrationDataReader.register(type(reader))
    dest = Path(dest)
    dest.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        staged = Path(tmp) / "float.onnx"
        onnx.save(model, str(staged))
        quantize_static(str(staged), str(dest), reader, quant_format=QuantFormat.QDQ, per_channel=True,
                        activation_type=QuantType.QUInt8, weight_type=QuantType.QInt8,
                        nodes_to_exclude=head_convolutions(model))
    dest.with_name(f"{dest.stem}.names").write_text("\n".join(detector.names) + "\n")  # same classes, same order
    check = Detector(dest, input_size=input_size, input_aspect=input_aspect, intra_op_threads=1)
    check.detect(np.zeros((480, 640, 3), np.uint8))
    return dest
