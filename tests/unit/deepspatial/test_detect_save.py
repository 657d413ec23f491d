"""`deepspatial detect --save` with the real model: labelled boxes, directories and globs, a summary per image."""
import io
import json
import os

import imageio.v3 as iio
import numpy as np
import pytest
from skimage import data

from deepspatial.detect_images import detect_files, draw_detections

pytestmark = pytest.mark.model


@pytest.fixture()
def photos(tmp_path):
    folder = tmp_path / "photos"
    folder.mkdir()
    iio.imwrite(folder / "coffee.png", data.coffee())
    iio.imwrite(folder / "astronaut.png", data.astronaut())
    (folder / "notes.txt").write_text("not an image, and not picked from a directory")
    return folder


def run(detector, names, save=None):
    out, summary = io.StringIO(), io.StringIO()
    status = detect_files(detector, names, out, str(save) if save else None, summary=summary)
    return status, [json.loads(line) for line in out.getvalue().splitlines()], summary.getvalue().splitlines()


def test_saved_image_carries_a_label_beyond_the_box_outline(detector, photos, tmp_path):
    status, lines, summary = run(detector, [str(photos / "coffee.png")], save=tmp_path / "out")
    assert status == 0 and "cup" in lines[0]["classes"]
    saved = iio.imread(lines[0]["saved"])
    image = iio.imread(photos / "coffee.png")
    detections = detector.detect(image)
    boxes_only = draw_detections(image, detections, detector.names, labels=False)
    differs = np.any(saved != boxes_only, axis=2)
    cup = next(d for d in detections if d.class_name == "cup")
    x1, y1 = (int(v) for v in cup.box.corners[:2])
    # the tag sits on the box's top edge: pixels there differ from the outline-only drawing
    assert differs[max(y1 - 25, 0):y1 + 25, x1:x1 + 60].sum() > 100
    # and the tag holds two colours, its fill and its text, not a smear of the photo
    tag = saved[max(y1 - 25, 0):y1 + 25, x1:x1 + 60][differs[max(y1 - 25, 0):y1 + 25, x1:x1 + 60]]
    assert len({tuple(p) for p in tag}) >= 2
    assert summary[0].startswith("coffee.png: 600x400 ") and "1 cup 0." in summary[0] and summary[0].endswith(" ms")


def test_a_directory_gives_every_image_in_it(detector, photos):
    status, lines, summary = run(detector, [str(photos)])
    assert status == 0
    assert [os.path.basename(line["file"]) for line in lines] == ["astronaut.png", "coffee.png"]
    assert len(summary) == 2 and "person" in summary[0]


def test_a_glob_is_expanded(detector, photos):
    status, lines, _ = run(detector, [str(photos / "c*.png")])
    assert status == 0 and [os.path.basename(line["file"]) for line in lines] == ["coffee.png"]


def test_a_glob_matching_nothing_is_refused(detector, photos):
    status, lines, summary = run(detector, [str(photos / "*.jpg")])
    assert status != 0
