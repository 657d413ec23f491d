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


@pytest.fixture(scope="module")
def detector():
    path = os.environ.get("DEEPSPATIAL_MODEL")
    if not path:
        pytest.skip("DEEPSPATIAL_MODEL is not set (make test sets it when ../shared/models exists)")
    return Detector(path)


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
