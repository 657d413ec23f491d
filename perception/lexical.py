"""Lexical analysis (SPEC 3.2): a detection box + aligned depth + intrinsics -> a Token with a 3D point.

Both papers average the depth points of a central crop of the box (DeepSpatial +-10 % = a 0.2 crop,
I3P +-30 % = 0.6) and divide by the crop's full pixel count (DeepSpatial eq. 2-4), which pulls the point
towards the camera whenever depth has holes. We skip invalid depth (0, NaN, inf, outside the camera's
range, I3P Algorithm 1), divide by the number of *valid* points, and default to the median, which a box
that bleeds onto the background cannot drag away. No valid point -> no position: the token is kept for
the image but never tracked. An organised point cloud (HxWx3, optical frame) is accepted in place of
the depth image.

Pixel conventions: pixel (u, v) is column u, row v of the array and covers [u, u+1) x [v, v+1) for box
clipping; deprojection puts its ray at (u - cx) / fx, (v - cy) / fy as ROS' depth_image_proc does.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Iterable, Literal, Optional

import numpy as np
from pydantic import Field, model_validator

from perception.egomotion import CameraExtrinsic
from perception.params import Params
from perception.types import Box, Detection, Intrinsics, RobotState, Token

# ITU-R BT.601 luma, as OpenCV's RGB2GRAY
_LUMA_RGB = np.array([0.299, 0.587, 0.114])


class DepthRange(Params):
    """The depth a camera measures well (metres): readings outside it are invalid (the ``camera`` section)."""

    min_range_m: float = Field(0.3, ge=0.0, le=100.0)
    max_range_m: float = Field(6.0, gt=0.0, le=100.0)

    @model_validator(mode="after")
    def _range_ordered(self):
        if self.min_range_m >= self.max_range_m:
            raise ValueError("min_range_m must be below max_range_m")
        return self


class LexicalConfig(Params):
    """Box -> 3D point (SPEC 3.2), the ``lexical`` section. crop_fraction 0.2 is DeepSpatial's +-10 %, 0.6 is
    I3P's +-30 %.

    ``crop_fraction``: side of the central crop as a fraction of the (clipped) box side.
    ``estimator``: "median" (default, per axis) or "mean" (the papers', over valid points).
    ``min_valid_points``: fewer valid depth points than this -> no position.
    ``hist_bins``: grey-level histogram bins over [0, 256).
    """

    crop_fraction: float = Field(0.2, gt=0.0, le=1.0)
    estimator: Literal["median", "mean"] = "median"
    min_valid_points: int = Field(1, ge=1)
    hist_bins: int = Field(256, ge=2, le=256)


class LexicalParams(LexicalConfig, DepthRange):
    """Everything one frame's lexical analysis needs: the ``lexical`` section, the camera's depth range,
    and how the images are encoded.

    ``depth_unit_m``: metres per count of an integer (uint16) depth image; float images are metres.
    ``bgr``: the colour image is BGR (OpenCV order) rather than RGB.
    """

    depth_unit_m: float = Field(0.001, gt=0.0, le=1.0)
    bgr: bool = False

    @classmethod
    def of(cls, lexical: LexicalConfig, depth_range: DepthRange, **encoding) -> "LexicalParams":
        """The lexical section and a camera's range (any ``DepthRange``: the camera section is one)."""
        return cls(**lexical.model_dump(), min_range_m=depth_range.min_range_m,
                   max_range_m=depth_range.max_range_m, **encoding)


@dataclass(frozen=True)
class PixelRect:
    """Half-open pixel bounds: columns u0..u1-1, rows v0..v1-1."""

    u0: int
    v0: int
    u1: int
    v1: int

    @property
    def area(self) -> int:
        return (self.u1 - self.u0) * (self.v1 - self.v0)


def clip_box(box: Box, width: int, height: int) -> tuple[float, float, float, float]:
    """Box corners clipped to the image [0, width] x [0, height]; ValueError if degenerate or outside."""
    vals = (box.cx, box.cy, box.w, box.h)
    if not all(math.isfinite(v) for v in vals):
        raise ValueError(f"box has a non-finite value: {box}")
    if box.w <= 0 or box.h <= 0:
        raise ValueError(f"box has no area: {box}")
    x1, y1, x2, y2 = box.corners
    x1, y1, x2, y2 = max(x1, 0.0), max(y1, 0.0), min(x2, float(width)), min(y2, float(height))
    if x2 <= x1 or y2 <= y1:
        raise ValueError(f"box lies outside the {width}x{height} image: {box}")
    return x1, y1, x2, y2


def _pixels(x1: float, y1: float, x2: float, y2: float, width: int, height: int) -> PixelRect:
    """Every pixel the rectangle overlaps (at least one), inside the image."""
    u0, v0 = max(int(math.floor(x1)), 0), max(int(math.floor(y1)), 0)
    u1, v1 = min(int(math.ceil(x2)), width), min(int(math.ceil(y2)), height)
    return PixelRect(min(u0, width - 1), min(v0, height - 1), max(u1, u0 + 1), max(v1, v0 + 1))


def box_pixels(box: Box, width: int, height: int) -> PixelRect:
    """The pixels of the box, clipped to the image (the histogram's crop)."""
    return _pixels(*clip_box(box, width, height), width, height)


def central_crop(box: Box, fraction: float, width: int, height: int) -> PixelRect:
    """The central ``fraction`` of the clipped box: 0.2 is DeepSpatial's +-10 %, 0.6 is I3P's +-30 %."""
    x1, y1, x2, y2 = clip_box(box, width, height)
    cx, cy = (x1 + x2) / 2.0, (y1 + y2) / 2.0
    hw, hh = fraction * (x2 - x1) / 2.0, fraction * (y2 - y1) / 2.0
    return _pixels(cx - hw, cy - hh, cx + hw, cy + hh, width, height)


def depth_metres(depth: np.ndarray, rect: PixelRect, depth_unit_m: float) -> np.ndarray:
    """The rect of a uint16 (counts of ``depth_unit_m``) or float (metres) depth image, float64 metres."""
    crop = depth[rect.v0:rect.v1, rect.u0:rect.u1]
    if np.issubdtype(depth.dtype, np.integer):
        return crop.astype(np.float64) * depth_unit_m
    if np.issubdtype(depth.dtype, np.floating):
        return crop.astype(np.float64)
    raise ValueError(f"depth image must be uint16 (counts of depth_unit_m) or float (m), got dtype {depth.dtype}")


def position_from_depth(depth: np.ndarray, rect: PixelRect, k: Intrinsics,
                        params: LexicalParams) -> tuple[Optional[tuple[float, float, float]], int]:
    """(3D point in the optical frame or None, number of valid depth points) over ``rect``.

    Invalid depth (0, NaN, inf, < min_range_m, > max_range_m) is skipped; the mean divides by the
    number of valid points (the papers' erratum), the median is taken per axis.
    """
    if depth.ndim == 3:
        return position_from_cloud(depth, rect, params)
    z = depth_metres(depth, rect, params.depth_unit_m)
    with np.errstate(invalid="ignore"):
        valid = np.isfinite(z) & (z > 0.0) & (z >= params.min_range_m) & (z <= params.max_range_m)
    n = int(np.count_nonzero(valid))
    if n < params.min_valid_points or n == 0:
        return None, n
    rows, cols = np.nonzero(valid)
    zv = z[rows, cols]
    # X = (u - cx) Z / fx ; Y = (v - cy) Z / fy
    xv = (cols + (rect.u0 - k.cx)) * zv * (1.0 / k.fx)
    yv = (rows + (rect.v0 - k.cy)) * zv * (1.0 / k.fy)
    if params.estimator == "median":
        mx, my, mz = np.median(np.stack((xv, yv, zv)), axis=1)   # per axis, one partition pass
        return (float(mx), float(my), float(mz)), n
    # mean over the valid points only (the papers' eq. 2-4 divide by the whole crop: the erratum)
    return (float(xv.sum() / n), float(yv.sum() / n), float(zv.sum() / n)), n


def position_from_cloud(cloud: np.ndarray, rect: PixelRect,
                        params: LexicalParams) -> tuple[Optional[tuple[float, float, float]], int]:
    """As ``position_from_depth`` for an organised point cloud (HxWx3 float metres, optical frame).

    A point is valid when all three coordinates are finite and its z is inside the depth range.
    """
    pts = cloud[rect.v0:rect.v1, rect.u0:rect.u1, :3].astype(np.float64).reshape(-1, 3)
    z = pts[:, 2]
    with np.errstate(invalid="ignore"):
        valid = np.isfinite(pts).all(axis=1) & (z > 0.0) & (z >= params.min_range_m) & (z <= params.max_range_m)
    n = int(np.count_nonzero(valid))
    if n < params.min_valid_points or n == 0:
        return None, n
    v = pts[valid].T
    p = np.median(v, axis=1) if params.estimator == "median" else v.sum(axis=1) / n
    return (float(p[0]), float(p[1]), float(p[2])), n


def grey_image(colour: np.ndarray, bgr: bool = False) -> np.ndarray:
    """HxWx3 (RGB, or BGR when ``bgr``) -> HxW uint8 BT.601 luma, bit-exact with OpenCV's cvtColor.

    A 2-D input is taken as grey already. uint8 goes through OpenCV's 14-bit fixed point
    (Y = (4899 R + 9617 G + 1868 B + 2^13) >> 14); other dtypes through the float weights.
    """
    if colour.ndim == 2:
        return np.clip(colour, 0, 255).astype(np.uint8) if colour.dtype != np.uint8 else colour
    r, g, b = (colour[..., 2], colour[..., 1], colour[..., 0]) if bgr else \
        (colour[..., 0], colour[..., 1], colour[..., 2])
    if colour.dtype == np.uint8:
        y = (r.astype(np.int32) * 4899 + g.astype(np.int32) * 9617 + b.astype(np.int32) * 1868 + 8192) >> 14
        return y.astype(np.uint8)
    y = np.rint(r.astype(np.float64) * _LUMA_RGB[0] + g * _LUMA_RGB[1] + b * _LUMA_RGB[2])
    return np.clip(y, 0, 255).astype(np.uint8)


def grey_histogram(colour: np.ndarray, rect: PixelRect, bins: int = 256, bgr: bool = False) -> np.ndarray:
    """Counts of the grey levels (BT.601 luma, 0..255) of ``rect``, in ``bins`` equal bins over [0, 256).

    ``colour`` is the colour image or, already converted, its ``grey_image``.
    """
    grey = grey_image(colour[rect.v0:rect.v1, rect.u0:rect.u1], bgr)
    counts = np.bincount(grey.ravel(), minlength=256)
    if bins == 256:
        return counts
    return np.add.reduceat(counts, (np.arange(bins) * 256) // bins)


def histogram_peak_and_sum(counts: np.ndarray) -> tuple[int, float]:
    """I3P's two histogram features.

    peak: the grey level (0..255) of the fullest bin (its centre, rounded down; the first on ties), so
    the papers' |peak difference| <= 30 gate means the same at any bin count.
    sum: the sum of all histogram values, i.e. the number of pixels counted (I3P: "the sum of all
    values" of the histogram) — the clipped box's pixel area, a size cue for association.
    """
    bins = len(counts)
    i = int(np.argmax(counts))
    # bin i holds grey levels [floor(256 i / bins), floor(256 (i + 1) / bins))
    lo, hi = (i * 256) // bins, ((i + 1) * 256) // bins
    return (lo + hi - 1) // 2, float(counts.sum())


def _box_area(detections: list[Detection]) -> float:
    total = 0.0
    for d in detections:
        a = d.box.w * d.box.h
        total += a if math.isfinite(a) and a > 0 else 0.0
    return total


def _check_images(depth: np.ndarray, colour: Optional[np.ndarray], k: Intrinsics) -> tuple[int, int]:
    cloud = isinstance(depth, np.ndarray) and depth.ndim == 3 and depth.shape[2] == 3 \
        and np.issubdtype(depth.dtype, np.floating)
    if not isinstance(depth, np.ndarray) or not (depth.ndim == 2 or cloud):
        raise ValueError("depth must be an HxW depth image or an HxWx3 float organised point cloud, "
                         f"got {getattr(depth, 'shape', type(depth))}")
    h, w = depth.shape[:2]
    if h == 0 or w == 0:
        raise ValueError("depth image is empty")
    if colour is not None:
        if not isinstance(colour, np.ndarray) or colour.shape[:2] != (h, w) or colour.ndim not in (2, 3) \
                or (colour.ndim == 3 and colour.shape[2] < 3):
            raise ValueError(f"colour must be HxWx3 aligned with the {w}x{h} depth, "
                             f"got {getattr(colour, 'shape', type(colour))}")
    if (k.width and k.width != w) or (k.height and k.height != h):
        raise ValueError(f"intrinsics are for {k.width}x{k.height}, the images are {w}x{h}")
    return w, h


def token_from_detection(det: Detection, depth: np.ndarray, intrinsics: Intrinsics, stamp_s: float,
                         colour: Optional[np.ndarray] = None,
                         params: LexicalParams = LexicalParams()) -> Token:
    """One detection -> a Token with ``position_cam`` (optical frame, m) and no odom position yet.

    ``depth`` is the aligned depth image (HxW uint16 counts of ``depth_unit_m`` or float metres) or an
    organised point cloud (HxWx3 float metres in the optical frame; ``intrinsics`` then only check the
    size). Raises ValueError for a degenerate box (NaN, zero area, nothing inside the image) or bad
    images. Without a colour image the histogram fields stay 0.
    """
    w, h = _check_images(depth, colour, intrinsics)
    return _token(det, depth, intrinsics, stamp_s, colour, params, w, h)


def _token(det: Detection, depth: np.ndarray, k: Intrinsics, stamp_s: float, colour: Optional[np.ndarray],
           params: LexicalParams, w: int, h: int) -> Token:
    crop = central_crop(det.box, params.crop_fraction, w, h)
    position_cam, n = position_from_depth(depth, crop, k, params)
    if position_cam is not None and not all(math.isfinite(c) for c in position_cam):
        # absurd intrinsics (fx ~ 1e-300) or a cloud of 1e308s: an infinite point must not reach the tracker
        raise ValueError(f"box {det.box} deprojects to a non-finite point {position_cam}")
    peak, total = 0, 0.0
    if colour is not None:
        peak, total = histogram_peak_and_sum(grey_histogram(colour, box_pixels(det.box, w, h),
                                                            params.hist_bins, params.bgr))
    return Token(class_name=det.class_name, score=float(det.score), box=det.box, stamp_s=float(stamp_s),
                 position_cam=position_cam, position=None, hist_peak=peak, hist_sum=total, valid_points=n)


def tokens_for_frame(detections: Iterable[Detection], depth: np.ndarray, intrinsics: Intrinsics,
                     stamp_s: float, colour: Optional[np.ndarray] = None,
                     params: LexicalParams = LexicalParams(), pose: Optional[RobotState] = None,
                     extrinsic: Optional[CameraExtrinsic] = None, skip_invalid: bool = False) -> list[Token]:
    """All detections of one frame -> tokens, odom ``position`` filled when ``pose`` is given.

    ``pose`` is the base pose at the image stamp (``Egomotion.pose_at(stamp_s)``), ``extrinsic`` the
    camera mounting (``Egomotion.extrinsic``); all positions go to odom in one vectorised transform.
    Without a pose, ``position`` stays None and the tokens are not trackable (fail closed: no pose, no
    ground-frame motion). A degenerate box raises ValueError unless ``skip_invalid``, which drops it.
    """
    if pose is not None and extrinsic is None:
        raise ValueError("tokens_for_frame: a pose needs the camera extrinsic to reach the odom frame")
    w, h = _check_images(depth, colour, intrinsics)
    detections = list(detections)
    if colour is not None and colour.ndim == 3 and _box_area(detections) > w * h // 2:
        colour = grey_image(colour, params.bgr)   # boxes cover much of the image: convert it once
    tokens = []
    for det in detections:
        try:
            tokens.append(_token(det, depth, intrinsics, stamp_s, colour, params, w, h))
        except ValueError:
            if not skip_invalid:
                raise
    if pose is None:
        return tokens
    idx = [i for i, t in enumerate(tokens) if t.position_cam is not None]
    if idx:
        odom = extrinsic.optical_to_odom(np.array([tokens[i].position_cam for i in idx]), pose)
        for row, i in enumerate(idx):
            tokens[i] = replace(tokens[i], position=tuple(float(c) for c in odom[row]))
    return tokens
