"""`deepspatial detect`'s image handling: any common PNG becomes RGB uint8; boxes are drawn clipped."""
import imageio.v3 as iio
import numpy as np
import pytest

from perception.types import Box, Detection
from deepspatial.detect_images import PALETTE, draw_detections, read_rgb


@pytest.mark.parametrize("pixels, first", [
    (np.full((20, 30), 200, np.uint8), (200, 200, 200)),                  # grey
    (np.full((20, 30, 4), (10, 20, 30, 255), np.uint8), (10, 20, 30)),    # RGBA: alpha dropped
    (np.full((20, 30), 51400, np.uint16), (200, 200, 200)),               # 16-bit grey: top byte
])
def test_read_rgb_normalises_to_rgb_uint8(tmp_path, pixels, first):
    path = tmp_path / "img.png"
    iio.imwrite(path, pixels)
    img = read_rgb(path)
    assert img.shape == (20, 30, 3) and img.dtype == np.uint8
    assert np.all(img == np.array(first, np.uint8))


def test_read_rgb_rejects_what_is_not_an_image(tmp_path):
    bad = tmp_path / "bad.png"
    bad.write_bytes(b"not an image")
    with pytest.raises(Exception):
        read_rgb(bad)


def test_boxes_are_outlined_in_their_class_colour_and_clipped():
    img = np.zeros((50, 80, 3), np.uint8)
    dets = [Detection(Box.from_corners(10, 10, 40, 30), "cup", 0.9),
            Detection(Box.from_corners(60, 20, 120, 70), "person", 0.8)]  # runs off the image
    out = draw_detections(img, dets, ["person", "bicycle", "cup"], thickness_px=2, labels=False)
    assert np.all(img == 0)  # a copy, the input untouched
    assert tuple(out[10, 25]) == tuple(PALETTE[2]) and tuple(out[20, 25]) == (0, 0, 0)
    assert tuple(out[20, 70]) == tuple(PALETTE[0]) and tuple(out[30, 79]) == tuple(PALETTE[0])  # clipped edge
    assert tuple(out[30, 70]) == (0, 0, 0)
