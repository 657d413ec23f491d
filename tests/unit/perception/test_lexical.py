"""Lexical analysis: box + aligned depth + intrinsics -> token position, valid points and histogram.

Positions are checked against a plain-loop reference written from the papers' description (central
crop, skip invalid depth, divide by the valid count), not against the module's own arithmetic.
"""
import math

import numpy as np
import pytest

from perception.egomotion import CameraExtrinsic
from perception.lexical import (LexicalParams, central_crop, grey_histogram, histogram_peak_and_sum,
                                token_from_detection, tokens_for_frame)
from perception.types import Box, Detection, Intrinsics, RobotState
from supervisor import config

W, H = 64, 48
K = Intrinsics(50.0, 52.0, 31.5, 23.5, W, H)


def _det(x1, y1, x2, y2, name="person"):
    return Detection(Box.from_corners(x1, y1, x2, y2), name, 0.9)


def _reference(depth_m, x1, y1, x2, y2, fraction, estimator="mean", lo=0.3, hi=6.0):
    """Plain loops: clip the box, take the central crop, deproject valid pixels, median or mean."""
    x1, y1, x2, y2 = max(x1, 0), max(y1, 0), min(x2, W), min(y2, H)
    cx, cy, hw, hh = (x1 + x2) / 2, (y1 + y2) / 2, fraction * (x2 - x1) / 2, fraction * (y2 - y1) / 2
    pts = []
    for v in range(H):
        for u in range(W):
            # pixel [u, u+1) x [v, v+1) overlaps the crop
            if u + 1 > cx - hw and u < cx + hw and v + 1 > cy - hh and v < cy + hh:
                z = float(depth_m[v, u])
                if math.isfinite(z) and z > 0 and lo <= z <= hi:
                    pts.append(((u - K.cx) * z / K.fx, (v - K.cy) * z / K.fy, z))
    if not pts:
        return None, 0
    a = np.array(pts)
    return tuple(np.median(a, axis=0) if estimator == "median" else a.sum(axis=0) / len(pts)), len(pts)


def _slanted_scene(rng):
    """A slanted surface with a box-shaped object in front of it, float32 metres."""
    u = np.arange(W)[None, :]
    v = np.arange(H)[:, None]
    depth = (3.0 + 0.02 * u + 0.01 * v + rng.normal(0, 0.01, (H, W))).astype(np.float32)
    depth[15:40, 25:40] = 2.0 + rng.normal(0, 0.01, (25, 15))
    return depth


@pytest.mark.parametrize("fraction", [0.2, 0.6, 1.0])
@pytest.mark.parametrize("estimator", ["median", "mean"])
@pytest.mark.parametrize("box", [(22, 10, 44, 42), (20.3, 12.7, 41.9, 39.1), (-30, -20, 30, 20), (50, 30, 90, 70)])
def test_position_matches_the_reference(fraction, estimator, box):
    depth = _slanted_scene(np.random.default_rng(3))
    depth[np.random.default_rng(4).random((H, W)) < 0.2] = np.nan
    tok = token_from_detection(_det(*box), depth, K, 1.0, params=LexicalParams(crop_fraction=fraction, estimator=estimator))
    want, n = _reference(depth, *box, fraction, estimator)
    assert tok.valid_points == n > 0
    assert tok.position_cam == pytest.approx(want, abs=1e-9)
    assert tok.position is None and tok.stamp_s == 1.0 and tok.class_name == "person"


@pytest.mark.parametrize("hole", [np.nan, 0.0, np.inf, -np.inf, 0.1, 9.0, -2.0])
def test_invalid_depth_is_skipped_and_normalised_by_valid_count(hole):
    depth = np.full((H, W), 2.0, np.float32)
    depth[np.random.default_rng(0).random((H, W)) < 0.5] = hole
    box = (16, 12, 48, 36)
    crop = central_crop(_det(*box).box, 0.6, W, H)
    n_valid = int(np.count_nonzero(depth[crop.v0:crop.v1, crop.u0:crop.u1] == 2.0))
    for est in ("median", "mean"):
        tok = token_from_detection(_det(*box), depth, K, 0.0, params=LexicalParams(crop_fraction=0.6, estimator=est))
        assert tok.valid_points == n_valid < crop.area
        assert tok.position_cam[2] == pytest.approx(2.0)   # the papers' printed normalisation gives ~1.0


@pytest.mark.parametrize("hole", [0.0, -1.0, np.nan])
def test_zero_depth_is_invalid_even_without_a_minimum_range(hole):
    depth = np.full((H, W), 1.0, np.float32)
    depth[:, ::2] = hole
    p = LexicalParams(crop_fraction=1.0, estimator="mean", min_range_m=0.0)
    t = token_from_detection(_det(10, 10, 20, 20), depth, K, 0.0, params=p)
    assert t.valid_points == 50 and t.position_cam[2] == pytest.approx(1.0)
    mm = np.where(np.isfinite(depth) & (depth > 0), depth * 1000, 0).astype(np.uint16)
    assert token_from_detection(_det(10, 10, 20, 20), mm, K, 0.0, params=p).valid_points == 50


def test_box_with_no_valid_depth_keeps_the_token_without_position():
    depth = np.full((H, W), np.nan, np.float32)
    depth[:, :5] = 2.0                                     # valid depth, but outside the box
    colour = np.full((H, W, 3), 120, np.uint8)
    toks = tokens_for_frame([_det(20, 10, 40, 40)], depth, K, 2.0, colour, pose=RobotState(0, 0, 0),
                            extrinsic=CameraExtrinsic())
    assert len(toks) == 1
    t = toks[0]
    assert t.position_cam is None and t.position is None and not t.has_position and t.valid_points == 0
    assert t.hist_peak == 120 and t.hist_sum == 20 * 30


def test_min_valid_points():
    depth = np.full((H, W), np.nan, np.float32)
    depth[24, 30:33] = 2.0
    p = LexicalParams(crop_fraction=1.0, min_valid_points=4)
    t = token_from_detection(_det(20, 10, 40, 40), depth, K, 0.0, params=p)
    assert t.position_cam is None and t.valid_points == 3


@pytest.mark.parametrize("estimator", ["median", "mean"])
def test_uint16_millimetres_and_float32_metres_agree(estimator):
    rng = np.random.default_rng(7)
    mm = rng.integers(500, 5000, (H, W)).astype(np.uint16)
    mm[rng.random((H, W)) < 0.3] = 0
    metres = mm.astype(np.float32) / 1000.0
    metres[mm == 0] = np.nan
    p = LexicalParams(crop_fraction=0.6, estimator=estimator)
    a = token_from_detection(_det(10, 5, 50, 45), mm, K, 0.0, params=p)
    b = token_from_detection(_det(10, 5, 50, 45), metres, K, 0.0, params=p)
    assert a.valid_points == b.valid_points > 0
    assert a.position_cam == pytest.approx(b.position_cam, abs=1e-6)


@pytest.mark.parametrize("fraction, estimator, robust", [
    (0.2, "median", True), (0.2, "mean", True),
    (0.6, "median", True), (0.6, "mean", False),         # I3P's 60 % crop bleeds onto the wall
])
def test_background_bleeding(fraction, estimator, robust):
    """A person (2 m) fills the middle 40 % of the box width; the wall behind is at 5 m."""
    depth = np.full((H, W), 5.0, np.float32)
    depth[:, 24:40] = 2.0                                  # box 12..52 is 40 px wide: 16 px of person
    t = token_from_detection(_det(12, 4, 52, 44), depth, K, 0.0, params=LexicalParams(crop_fraction=fraction, estimator=estimator))
    assert (abs(t.position_cam[2] - 2.0) < 0.05) is robust
    if not robust:
        assert t.position_cam[2] > 2.5


@pytest.mark.parametrize("box", [
    Box(float("nan"), 10, 5, 5), Box(10, 10, float("inf"), 5), Box(10, 10, 0, 5), Box(10, 10, 5, -1),
    Box.from_corners(-20, -20, -1, -1), Box.from_corners(W, 0, W + 10, 10), Box.from_corners(0, H + 1, 5, H + 9),
])
def test_degenerate_boxes_are_rejected(box):
    depth = np.full((H, W), 2.0, np.float32)
    det = Detection(box, "person", 0.5)
    with pytest.raises(ValueError):
        token_from_detection(det, depth, K, 0.0)
    good = _det(10, 10, 20, 20)
    with pytest.raises(ValueError):
        tokens_for_frame([good, det], depth, K, 0.0)
    assert len(tokens_for_frame([good, det], depth, K, 0.0, skip_invalid=True)) == 1


def test_tiny_box_still_gets_one_pixel():
    depth = np.full((H, W), 2.5, np.float32)
    t = token_from_detection(_det(30.2, 20.2, 30.4, 20.4), depth, K, 0.0)
    assert t.valid_points == 1 and t.position_cam[2] == pytest.approx(2.5)


@pytest.mark.parametrize("bgr", [False, True])
@pytest.mark.parametrize("bins, tol", [(256, 0), (64, 2), (16, 8)])
def test_grey_histogram_peak_and_sum(bgr, bins, tol):
    colour = np.zeros((H, W, 3), np.uint8)
    colour[...] = (200, 30, 10)                             # outside the box: not counted
    rgb = np.array([90, 110, 60], np.uint8)                 # luma 0.299*90+0.587*110+0.114*60 = 98.26 -> 98
    colour[10:30, 10:40] = rgb[::-1] if bgr else rgb
    colour[10:12, 10:40] = 255                              # a minority of bright pixels
    depth = np.full((H, W), 2.0, np.float32)
    t = token_from_detection(_det(10, 10, 40, 30), depth, K, 0.0, colour, LexicalParams(hist_bins=bins, bgr=bgr))
    assert abs(t.hist_peak - 98) <= tol
    assert t.hist_sum == 20 * 30
    counts = grey_histogram(colour, central_crop(_det(10, 10, 40, 30).box, 1.0, W, H), bins, bgr)
    assert len(counts) == bins and counts.sum() == 600
    assert histogram_peak_and_sum(counts) == (t.hist_peak, 600.0)


def test_greyscale_colour_input_and_partly_outside_box_histogram():
    grey = np.full((H, W), 40, np.uint8)
    depth = np.full((H, W), 2.0, np.float32)
    t = token_from_detection(_det(-10, -10, 10, 20), depth, K, 0.0, grey)
    assert t.hist_peak == 40 and t.hist_sum == 10 * 20      # clipped to the image


def test_tokens_for_frame_fills_odom_positions_through_the_pose():
    depth = _slanted_scene(np.random.default_rng(1))
    ext = CameraExtrinsic((0.2, 0.0, 0.5), (0.0, 0.2, 0.0))
    pose = RobotState(1.0, -2.0, 0.7)
    dets = [_det(22, 10, 44, 42), _det(0, 0, 10, 10, "chair"), _det(40, 30, 64, 48, "dog")]
    toks = tokens_for_frame(dets, depth, K, 5.0, pose=pose, extrinsic=ext)
    assert [t.class_name for t in toks] == ["person", "chair", "dog"]
    for t in toks:
        assert t.position == pytest.approx(tuple(ext.optical_to_odom(np.array(t.position_cam), pose)))
    no_pose = tokens_for_frame(dets, depth, K, 5.0)
    assert all(t.position is None and t.position_cam is not None for t in no_pose)
    with pytest.raises(ValueError, match="extrinsic"):
        tokens_for_frame(dets, depth, K, 5.0, pose=pose)


@pytest.mark.parametrize("depth, colour, k", [
    (np.zeros((H, W, 1), np.float32), None, K),                      # not HxW
    (np.zeros((H, W), np.float32), np.zeros((H, W + 1, 3), np.uint8), K),  # misaligned colour
    (np.zeros((H, W), np.float32), None, Intrinsics(50, 50, 32, 24, 640, 480)),  # wrong intrinsics size
    (np.zeros((H, W), bool), None, K),                              # not a depth dtype
])
def test_bad_images_are_rejected(depth, colour, k):
    with pytest.raises(ValueError):
        token_from_detection(_det(10, 10, 20, 20), depth, k, 0.0, colour)


def test_intrinsics_from_camera_info_k():
    k = Intrinsics.from_k([615.0, 0.0, 320.5, 0.0, 616.0, 240.5, 0.0, 0.0, 1.0], 640, 480)
    assert (k.fx, k.fy, k.cx, k.cy, k.width, k.height) == (615.0, 616.0, 320.5, 240.5, 640, 480)
    with pytest.raises(ValueError):
        Intrinsics.from_k([1.0, 2.0])
    with pytest.raises(ValueError):
        Intrinsics(0.0, 1.0, 0.0, 0.0)
    with pytest.raises(ValueError):
        Intrinsics(float("nan"), 1.0, 0.0, 0.0)


def test_params_take_the_config_values_and_reject_bad_ones():
    cfg = config.Config()
    p = LexicalParams(**cfg.lexical.model_dump(), min_range_m=cfg.camera.min_range_m,
                      max_range_m=cfg.camera.max_range_m)
    assert p == LexicalParams()
    for bad in (dict(crop_fraction=0.0), dict(estimator="mode"), dict(min_valid_points=0), dict(hist_bins=1),
                dict(min_range_m=5.0, max_range_m=1.0), dict(depth_unit_m=0.0)):
        with pytest.raises(ValueError):
            LexicalParams(**bad)


@pytest.mark.parametrize("bgr", [False, True])
@pytest.mark.parametrize("dtype", [np.uint8, np.float32])
def test_frame_histograms_match_single_tokens(bgr, dtype):
    """Many large boxes make tokens_for_frame convert the image to grey once; the answer is the same."""
    rng = np.random.default_rng(5)
    colour = rng.integers(0, 256, (H, W, 3)).astype(dtype)
    colour[5:40, 5:60] = (250, 20, 130)
    depth = np.full((H, W), 2.0, np.float32)
    dets = [_det(0, 0, 64, 48), _det(5, 5, 60, 40), _det(-5, 10, 30, 60)]
    p = LexicalParams(hist_bins=32, bgr=bgr)
    frame = tokens_for_frame(dets, depth, K, 0.0, colour, p)
    single = [token_from_detection(d, depth, K, 0.0, colour, p) for d in dets]
    assert [(t.hist_peak, t.hist_sum) for t in frame] == [(t.hist_peak, t.hist_sum) for t in single]
    # the uniform block's luma: 0.299 R + 0.587 G + 0.114 B, channel order honoured
    r, g, b = (130, 20, 250) if bgr else (250, 20, 130)
    assert abs(frame[1].hist_peak - (0.299 * r + 0.587 * g + 0.114 * b)) < 8   # one 8-level bin


def test_tokens_survive_the_json_codec():
    import json

    from perception import codec
    depth = _slanted_scene(np.random.default_rng(2))
    colour = np.full((H, W, 3), 77, np.uint8)
    toks = tokens_for_frame([_det(22, 10, 44, 42)], depth, K, 3.0, colour, pose=RobotState(1, 2, 0.3),
                            extrinsic=CameraExtrinsic())
    assert codec.decode_token(json.loads(json.dumps(codec.encode(toks[0])))) == toks[0]


@pytest.mark.parametrize("estimator", ["median", "mean"])
def test_organised_point_cloud_gives_the_depth_image_answer(estimator):
    depth = _slanted_scene(np.random.default_rng(9))
    depth[np.random.default_rng(10).random((H, W)) < 0.2] = np.nan
    u, v = np.meshgrid(np.arange(W), np.arange(H))
    cloud = np.stack(((u - K.cx) * depth / K.fx, (v - K.cy) * depth / K.fy, depth), axis=2).astype(np.float32)
    cloud[5, :, 0] = np.nan                                 # a broken x alone invalidates the point
    depth[5, :] = np.nan
    p = LexicalParams(crop_fraction=0.6, estimator=estimator)
    a = token_from_detection(_det(20, 2, 44, 42), depth, K, 0.0, params=p)
    b = token_from_detection(_det(20, 2, 44, 42), cloud, K, 0.0, params=p)
    assert a.valid_points == b.valid_points > 0
    assert a.position_cam == pytest.approx(b.position_cam, abs=1e-5)
    with pytest.raises(ValueError):
        token_from_detection(_det(20, 2, 44, 42), cloud[..., :2], K, 0.0)
