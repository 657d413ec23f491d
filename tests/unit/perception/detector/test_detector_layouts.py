"""Every decoder layout through real onnxruntime sessions on tiny ONNX graphs with known outputs.

Each graph's output encodes hand-placed boxes; the expected detections are worked out here by hand:
the decode, the letterbox inverse (top-left for YOLOX, centred for ultralytics) and per-class NMS.
"""
import math

import numpy as np
import pytest

from tests.support.onnx_fixtures import constant_output_model, yolox_cells, yolox_row
from perception.decoders import YOLOX_PRE, ULTRALYTICS_PRE, infer_layout
from perception.detector import COCO80, Detector, DetectorError, batched_nms, letterbox, select_providers

IMAGE_W, IMAGE_H = 100, 50  # every test image: letterboxed into 64x64 at r = 0.64
R = 0.64


def image():
    return np.full((IMAGE_H, IMAGE_W, 3), 90, dtype=np.uint8)


def corners(cx, cy, w, h):
    return (cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2)


def assert_box(det, expected, tol=1e-3):
    np.testing.assert_allclose(det.box.corners, expected, atol=tol)


# --- YOLOX raw grid head ------------------------------------------------------------------------------
YOLOX_NAMES = "{0: 'person', 1: 'cup', 2: 'cat'}"


@pytest.fixture
def yolox_model(tmp_path):
    cells = yolox_cells((64, 64))
    out = np.zeros((1, len(cells), 8))
    box = (28.0, 18.0, 20.0, 10.0)  # input pixels, cx cy w h
    for stride, b, obj, cls in [
        (8, box, 0.9, {1: 0.95}),                       # cup 0.855: kept
        (16, (30.4, 18.0, 20.0, 10.0), 0.8, {1: 0.9}),  # cup 0.72, IoU 0.786 with the first: suppressed
        (32, box, 0.9, {2: 0.7}),                       # cat 0.63 on the same box: another class, kept
        (32, (48.0, 16.0, 16.0, 16.0), 0.2, {0: 0.9}),  # person 0.18: below the 0.3 threshold
    ]:
        idx, row = yolox_row(cells, stride, b, obj, cls, 3)
        out[0, idx] = row
    return constant_output_model(tmp_path / "yolox_tiny.onnx", out, metadata={"names": YOLOX_NAMES}), box


def test_yolox_decode_letterbox_inverse_and_nms(yolox_model):
    path, box = yolox_model
    det = Detector(path, input_size=64)
    assert det.layout == "yolox" and det.names == ["person", "cup", "cat"]
    assert det.names_source == "model metadata 'names'"
    found = det.detect(image())
    assert [(d.class_name, round(d.score, 4)) for d in found] == [("cup", 0.855), ("cat", 0.63)]
    expected = tuple(v / R for v in corners(*box))  # top-left letterbox: divide by the scale only
    for d in found:
        assert_box(d, expected)


def test_class_filter_and_thresholds(yolox_model):
    path, _ = yolox_model
    assert [d.class_name for d in Detector(path, input_size=64, classes=["cat"]).detect(image())] == ["cat"]
    assert [d.class_name for d in Detector(path, input_size=64, score_threshold=0.7).detect(image())] == ["cup"]
    low = Detector(path, input_size=64, score_threshold=0.1).detect(image())
    assert sorted(d.class_name for d in low) == ["cat", "cup", "person"]
    # the IoU 0.786 duplicate survives an NMS that only suppresses above 0.8
    loose = Detector(path, input_size=64, iou_threshold=0.8).detect(image())
    assert [d.class_name for d in loose] == ["cup", "cup", "cat"]
    with pytest.raises(DetectorError, match="dog"):
        Detector(path, input_size=64, classes=["dog"])


def test_bgr_input_gives_the_same_boxes(yolox_model):
    path, _ = yolox_model
    det = Detector(path, input_size=64)
    assert det.detect(image(), bgr=True) == det.detect(image())


# --- YOLOv8 / YOLO11 [1, 4+C, N] -----------------------------------------------------------------------
def test_yolov8_layout_with_builtin_coco_names(tmp_path):
    n = 84  # 8x8 + 4x4 + 2x2 anchor points at 64x64; the output [1, 84, 84] is square: names decide
    rows = np.zeros((n, 4 + 80))
    rows[0, :4], rows[0, 4 + 0] = (32, 32, 40, 20), 0.9    # person 0.9
    rows[1, :4], rows[1, 4 + 0] = (34, 32, 40, 20), 0.7    # person 0.7, IoU 0.905: suppressed
    rows[2, :4], rows[2, 4 + 5] = (32, 32, 40, 20), 0.6    # bus 0.6, same box: kept
    rows[3, :4], rows[3, 4 + 0] = (10, 40, 8, 8), 0.5      # person far from the first: kept
    rows[4, :4], rows[4, 4 + 0] = (50, 50, 8, 8), 0.29     # below threshold
    path = constant_output_model(tmp_path / "v8.onnx", rows.T[None])
    det = Detector(path, input_size=64)
    assert det.layout == "yolov8" and det.names == list(COCO80) and det.names_source == "built-in COCO-80"
    found = det.detect(image())
    assert [(d.class_name, round(d.score, 4)) for d in found] == [("person", 0.9), ("bus", 0.6), ("person", 0.5)]
    # centred letterbox: 100x50 -> 64x32, pad_y = round(16 - 0.1) = 16
    inv = lambda x1, y1, x2, y2: (x1 / R, (y1 - 16) / R, x2 / R, (y2 - 16) / R)
    assert_box(found[0], inv(*corners(32, 32, 40, 20)))
    assert_box(found[1], inv(*corners(32, 32, 40, 20)))
    assert_box(found[2], inv(*corners(10, 40, 8, 8)))


# --- YOLOv5 [1, N, 5+C] --------------------------------------------------------------------------------
def test_yolov5_layout_with_names_file_and_clipping(tmp_path):
    n = 3 * 84
    rows = np.zeros((n, 5 + 2))
    rows[7] = (20, 30, 16, 12, 0.9, 0.1, 0.8)      # 'b' 0.72
    rows[8] = (21, 30, 16, 12, 0.8, 0.0, 0.8)      # 'b' 0.64, IoU 0.88: suppressed
    rows[9] = (62, 46, 10, 10, 0.95, 0.9, 0.2)     # 'a' 0.855, reaches past the image: clipped
    path = constant_output_model(tmp_path / "v5.onnx", rows[None])
    (tmp_path / "v5.names").write_text("a\nb\n")
    det = Detector(path, input_size=64)
    assert det.layout == "yolov5" and det.names == ["a", "b"]
    found = det.detect(image())
    assert [(d.class_name, round(d.score, 4)) for d in found] == [("a", 0.855), ("b", 0.72)]
    inv = lambda x1, y1, x2, y2: (x1 / R, (y1 - 16) / R, x2 / R, (y2 - 16) / R)
    x1, y1, x2, y2 = inv(*corners(62, 46, 10, 10))
    assert_box(found[0], (x1, y1, min(x2, IMAGE_W), min(y2, IMAGE_H)))
    assert found[0].box.corners[2] == IMAGE_W
    assert_box(found[1], inv(*corners(20, 30, 16, 12)))


def test_layout_can_be_forced(tmp_path):
    rows = np.zeros((1, 84, 85))  # fits yolox (C=80) for a 64x64 input
    rows[0, 3] = (30, 30, 10, 10, 0.9) + (0.9,) + (0.0,) * 79  # as yolov5: absolute cx,cy,w,h in pixels
    path = constant_output_model(tmp_path / "decoded_yolox.onnx", rows)
    assert Detector(path, input_size=64).layout == "yolox"
    forced = Detector(path, input_size=64, layout="yolov5")
    [d] = forced.detect(image())
    assert d.class_name == "person"
    assert_box(d, tuple(np.array([(25 - 0) / R, (25 - 16) / R, (35 - 0) / R, (35 - 16) / R])))


# --- load-time failures name the file -------------------------------------------------------------------
def test_corrupt_model_file_fails_at_load_naming_the_path(tmp_path):
    bad = tmp_path / "broken.onnx"
    bad.write_bytes(b"\x08\x07this is not a protobuf" * 50)
    with pytest.raises(DetectorError) as err:
        Detector(bad)
    assert str(bad) in str(err.value)


def test_missing_model_file_fails_naming_the_path(tmp_path):
    with pytest.raises(DetectorError, match="no such model file") as err:
        Detector(tmp_path / "absent.onnx")
    assert str(tmp_path / "absent.onnx") in str(err.value)


def test_unknown_output_shape_fails_at_load(tmp_path):
    path = constant_output_model(tmp_path / "odd.onnx", np.zeros((1, 10, 7)))
    with pytest.raises(DetectorError, match="matches no known layout") as err:
        Detector(path, input_size=64)
    assert str(path) in str(err.value)


def test_class_count_mismatch_fails_at_load(tmp_path):
    path = constant_output_model(tmp_path / "three.onnx", np.zeros((1, 84, 8)))  # yolox, 3 classes, no names
    with pytest.raises(DetectorError, match="3 classes but built-in COCO-80 gives 80 names"):
        Detector(path, input_size=64)


def test_a_fixed_input_that_does_not_run_at_another_size_names_its_exported_size(tmp_path):
    path = constant_output_model(tmp_path / "m.onnx", np.zeros((1, 84, 85)))  # its output ignores the input
    with pytest.raises(DetectorError, match="exported for 64x64, it does not run at 320x416.*input_size: 64"):
        Detector(path, input_size=416)


def test_halving_640x480_gives_the_bilinear_result_exactly():
    """The 2x2-mean fast path of the letterbox (640x480 -> 320) equals the general bilinear resize."""
    from perception.detector import Workspace, letterbox_into, resize_bilinear_chw

    rgb = np.random.default_rng(3).integers(0, 256, (480, 640, 3), dtype=np.uint8)
    for flip in (False, True):
        fast = np.empty((1, 3, 320, 320), np.float32)
        lb = letterbox_into(rgb, fast, YOLOX_PRE, flip_channels=flip, work=Workspace())
        general = np.full((1, 3, 320, 320), YOLOX_PRE.pad_value, np.float32)
        planar = np.ascontiguousarray(rgb.transpose(2, 0, 1)[::-1] if flip else rgb.transpose(2, 0, 1))
        resize_bilinear_chw(planar, general[0, :, :240, :320])
        assert lb.scale == 0.5 and np.array_equal(fast, general)
    odd = letterbox(np.zeros((481, 641, 3), np.uint8), (320, 320), YOLOX_PRE)[0]  # not exactly half: general path
    assert odd.shape == (1, 3, 320, 320)


def test_dynamic_input_takes_its_size_from_config(tmp_path):
    path = constant_output_model(tmp_path / "dyn.onnx", np.zeros((1, 84, 85)), dynamic_input=True)
    assert Detector(path, input_size=64).input_hw == (64, 64)  # 84 cells = a 64x64 grid
    with pytest.raises(DetectorError, match="matches no known layout for input 320x416"):
        Detector(path, input_size=416)                      # height 416 * 0.75 = 312 -> 320 (stride 32)
    with pytest.raises(DetectorError, match="matches no known layout for input 416x416"):
        Detector(path, input_size=416, input_aspect=1.0)


def test_input_height_is_the_aspect_rounded_up_to_the_stride():
    from perception.detector import DetectorParams

    assert [DetectorParams(input_size=s).input_height for s in (64, 320, 416, 640)] == [64, 256, 320, 480]
    assert DetectorParams(input_size=320, input_aspect=1.0).input_height == 320
    with pytest.raises(ValueError, match="input_aspect"):
        DetectorParams(input_aspect=0.0)


def test_bad_layout_name_and_bad_image(tmp_path):
    path = constant_output_model(tmp_path / "m.onnx", np.zeros((1, 84, 85)))
    with pytest.raises(DetectorError, match="layout: Input should be 'auto', 'yolox', 'yolov5' or 'yolov8'"):
        Detector(path, input_size=64, layout="yolov9")
    det = Detector(path, input_size=64)
    for bad in (np.zeros((10, 10), np.uint8), np.zeros((10, 10, 3), np.float32), np.zeros((10, 10, 4), np.uint8)):
        with pytest.raises(ValueError, match="HxWx3 uint8"):
            det.detect(bad)
    assert det.detect(image()) == []


# --- the numpy pieces on their own ----------------------------------------------------------------------
def test_letterbox_placement_channel_order_and_scale():
    img = np.zeros((IMAGE_H, IMAGE_W, 3), np.uint8)
    img[...] = (10, 20, 30)  # RGB
    blob, lb = letterbox(img, (64, 64), YOLOX_PRE, flip_channels=True)
    assert blob.shape == (1, 3, 64, 64) and (lb.scale, lb.pad_x, lb.pad_y) == (R, 0.0, 0.0)
    np.testing.assert_array_equal(blob[0, :, :32, :].reshape(3, -1).T[0], (30, 20, 10))  # BGR, 0-255
    assert np.all(blob[0, :, 32:, :] == 114)
    blob, lb = letterbox(img, (64, 64), ULTRALYTICS_PRE)
    assert (lb.pad_x, lb.pad_y) == (0.0, 16.0)
    np.testing.assert_allclose(blob[0, :, 16:48, :].reshape(3, -1).T[0], np.array([10, 20, 30]) / 255, rtol=1e-6)
    np.testing.assert_allclose(blob[0, :, :16], 114 / 255, rtol=1e-6)
    np.testing.assert_allclose(blob[0, :, 48:], 114 / 255, rtol=1e-6)


def test_letterbox_resize_is_bilinear():
    ramp = np.tile(np.arange(0, 200, 2, dtype=np.uint8)[None, :, None], (50, 1, 3))  # value = 2 * column
    blob, _ = letterbox(ramp, (64, 64), YOLOX_PRE)
    xs = np.clip((np.arange(64) + 0.5) / R - 0.5, 0, 99)
    np.testing.assert_allclose(blob[0, 0, 5, :], 2 * xs, atol=1e-3)


def test_batched_nms_is_per_class():
    boxes = np.array([[0, 0, 10, 10], [1, 0, 11, 10], [0, 0, 10, 10], [20, 20, 30, 30]], float)
    scores = np.array([0.9, 0.8, 0.7, 0.6])
    classes = np.array([0, 0, 1, 0])
    assert batched_nms(boxes, scores, classes, 0.5).tolist() == [0, 2, 3]
    assert batched_nms(boxes, scores, np.zeros(4, int), 0.5).tolist() == [0, 3]
    assert batched_nms(boxes, scores, classes, 0.9).tolist() == [0, 1, 2, 3]  # IoU 0.818 kept at 0.9
    assert batched_nms(np.zeros((0, 4)), np.zeros(0), np.zeros(0, int), 0.5).tolist() == []


def test_infer_layout_from_shapes():
    assert infer_layout((1, 3549, 85), (416, 416), 80) == "yolox"
    assert infer_layout((1, 10647, 85), (416, 416), 80) == "yolov5"
    assert infer_layout((1, 25200, 85), (640, 640), 80) == "yolov5"
    assert infer_layout((1, 84, 8400), (640, 640), 80) == "yolov8"
    assert infer_layout((1, 84, 84), (64, 64), 80) == "yolov8"
    assert infer_layout((1, 84, 84), (64, 64), 79) == "yolox"
    with pytest.raises(ValueError, match="no known layout"):
        infer_layout((1, 100, 85), (416, 416), 80)


def test_provider_selection_skips_unavailable_and_rejects_unknown():
    import onnxruntime as ort

    chosen = select_providers(["CUDAExecutionProvider", "CPUExecutionProvider"])
    assert chosen[-1] == "CPUExecutionProvider"
    assert ("CUDAExecutionProvider" in chosen) == ("CUDAExecutionProvider" in ort.get_available_providers())
    auto = select_providers(["auto"])
    assert auto[-1] == "CPUExecutionProvider" and set(auto) <= set(ort.get_available_providers())
    with pytest.raises(DetectorError, match="unknown execution provider"):
        select_providers(["WarpDriveExecutionProvider"])


def test_options_of_a_provider_not_chosen_are_ignored(tmp_path):
    path = constant_output_model(tmp_path / "m.onnx", np.zeros((1, 84, 85)))
    det = Detector(path, input_size=64, providers=["auto"],
                   provider_options={"TensorrtExecutionProvider": {"trt_engine_cache_enable": "True"}})
    assert det.providers[-1] == "CPUExecutionProvider" and det.detect(image()) == []
