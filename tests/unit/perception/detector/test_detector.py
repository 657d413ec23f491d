"""The shipped default model (YOLOX-Nano) on real photos: skimage's astronaut is a person, coffee a cup."""
import os

import numpy as np
import pytest
from skimage import data

from perception.detector import Detector

pytestmark = pytest.mark.model

# Hand-measured on the 512x512 photo: hair top to the bottom edge, left sleeve to right shoulder.
ASTRONAUT_BOX = (18.0, 14.0, 362.0, 512.0)
# Hand-measured on the 600x400 photo: the cup's rim, handle and base (saucer excluded).
CUP_BOX = (170.0, 20.0, 415.0, 290.0)


def iou(a, b):
    iw = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    ih = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = iw * ih
    return inter / ((a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter)


def test_astronaut_is_a_person(detector):
    people = [d for d in detector.detect(data.astronaut()) if d.class_name == "person"]
    assert people, "no person found in skimage.data.astronaut()"
    best = max(people, key=lambda d: d.score)
    assert best.score >= 0.8
    assert iou(best.box.corners, ASTRONAUT_BOX) >= 0.5


def test_coffee_is_a_cup(detector):
    cups = [d for d in detector.detect(data.coffee()) if d.class_name == "cup"]
    assert cups, "no cup found in skimage.data.coffee()"
    assert iou(max(cups, key=lambda d: d.score).box.corners, CUP_BOX) >= 0.5


def test_bgr_order_and_grey_frames_are_handled(detector):
    rgb = data.astronaut()
    assert detector.detect(np.ascontiguousarray(rgb[..., ::-1]), bgr=True) == detector.detect(rgb)
    assert detector.detect(np.full((480, 640, 3), 128, np.uint8)) == []


@pytest.fixture(scope="module")
def quality_reference(detector):
    from sim.bench import photo_set

    images = photo_set.quality_set()
    reference = Detector(detector.path, input_size=416, input_aspect=1.0, intra_op_threads=1)  # the export
    return images, [photo_set.reference_boxes(reference.detect(img.rgb)) for img in images]


def test_the_default_input_size_finds_what_the_416_model_finds(quality_reference):
    """Issue 16's rule for a faster default: >= 95 % of the FP32 416 boxes (score >= 0.5) found again."""
    from sim.bench import photo_set
    from supervisor.config import Config

    images, reference = quality_reference
    assert sum(map(len, reference)) >= 50  # the set is worth the name: photos and the walking person
    assert all(reference[k] for k, img in enumerate(images) if img.name.startswith("walk@") and img.name != "walk@8m")
    default = Config().detector
    found = photo_set.recall(images, reference, Detector(os.environ["DEEPSPATIAL_MODEL"], default).detect)
    assert found.share >= 0.95, f"{found}; missed: {found.missed}"


def test_a_much_smaller_input_loses_boxes_and_the_rule_says_so(quality_reference):
    """The comparison can fail: at 256 the small cups and cats go (measured 51/57)."""
    from sim.bench import photo_set

    images, reference = quality_reference
    found = photo_set.recall(images, reference, Detector(os.environ["DEEPSPATIAL_MODEL"], input_size=256,
                                                                 input_aspect=1.0).detect)
    assert found.share < 0.95 and found.missed


@pytest.mark.parametrize("aspect, hw", [(0.75, (256, 320)), (1.0, (320, 320))])
def test_the_fixed_416_export_runs_at_320_wide(detector, aspect, hw):
    small = Detector(detector.path, input_size=320, input_aspect=aspect)
    assert small.exported_hw == (416, 416) and small.input_hw == hw
    people = [d for d in small.detect(data.astronaut()) if d.class_name == "person"]
    assert people and iou(max(people, key=lambda d: d.score).box.corners, ASTRONAUT_BOX) >= 0.5


def test_model_quantize_writes_an_int8_model_that_loads(detector, tmp_path):
    """``deepspatial model quantize``: an int8 file with QDQ nodes, its names beside it, and it runs."""
    import onnx

    from deepspatial.quantize import quantize

    out = quantize(detector.path, tmp_path / "int8.onnx", input_size=320)
    ops = {n.op_type for n in onnx.load(str(out)).graph.node}
    assert {"QuantizeLinear", "DequantizeLinear"} <= ops
    assert (tmp_path / "int8.names").read_text().splitlines()[0] == "person"
    int8 = Detector(out, input_size=320, input_aspect=1.0)
    assert int8.names == detector.names and int8.exported_hw is None
    assert isinstance(int8.detect(data.astronaut()), list)
