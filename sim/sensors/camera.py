"""A synthetic RGB-D camera: RealSense-like colour, aligned depth (uint16 mm) and intrinsics from a scene.

Objects are fronto-parallel billboards cut from real photos (``sim.sensors.sprites``), placed at 3D positions and
scaled by the pinhole model over a background wall (and optionally a floor); painter's order plus a
z-test against the background give the occlusions. Depth holds each billboard's z on its mask pixels
and the background's elsewhere, with the D435's faults: range-dependent noise (sigma = k * z^2), random
dropout, holes along depth edges, and the invalid band on the left of near objects (the right imager
cannot see there; width fx * baseline * (1/z_near - 1/z_far)). Deterministic for a seed: the random
fields come from banks drawn once at construction, offset per frame by the camera's own generator.

Field of view: ONE horizontal FOV, square pixels. Default 55.0 deg at 640x480 (fx = fy ~= 615 px), the
D435's colour stream at 640x480 (its 69x42 deg sensor, cropped to 4:3). Aligned depth is resampled into
the colour camera, so it has the colour intrinsics, not the depth imager's 87x58 deg.

Frames: optical frame x right, y down, z forward (metres). A ``CameraPose`` (world x forward, y left,
z up, REP 103) lets scenes be written in a world frame instead.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np
from scipy.ndimage import maximum_filter1d

from perception.types import Box, Intrinsics
from sim.sensors.sprites import Sprite, sprite_for

Vec3 = tuple[float, float, float]
BACKGROUND_VARIANTS = 4


@dataclass(frozen=True)
class SceneObject:
    """One billboard: its class (picks the sprite), the 3D point of its centre, its physical height.

    ``position_m`` is in the optical frame, or in the world frame when the frame is rendered with a pose.
    ``height_m`` None = the sprite's default (person 1.7 m).
    """

    class_name: str
    position_m: Vec3
    height_m: Optional[float] = None


@dataclass(frozen=True)
class CameraPose:
    """The camera's optical centre in the world (x forward, y left, z up) and its yaw/pitch (rad)."""

    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    yaw_rad: float = 0.0
    pitch_rad: float = 0.0

    def to_optical(self, p_world: Vec3) -> Vec3:
        """World point -> optical frame: undo the pose, then body (x fwd, y left, z up) -> (x right, y down, z fwd)."""
        dx, dy, dz = p_world[0] - self.x, p_world[1] - self.y, p_world[2] - self.z
        cy, sy = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
        bx, by = cy * dx + sy * dy, -sy * dx + cy * dy  # yaw^-1
        cp, sp = math.cos(self.pitch_rad), math.sin(self.pitch_rad)
        bx, bz = cp * bx - sp * dz, sp * bx + cp * dz    # pitch^-1 (positive pitch looks down)
        return (-by, -bz, bx)


@dataclass(frozen=True)
class RenderedObject:
    """Ground truth of one object in one frame: optical-frame centre, visible box (None = unseen)."""

    class_name: str
    position_cam: Vec3
    box: Optional[Box]
    visible_px: int


@dataclass(frozen=True)
class RgbdFrame:
    """What a RealSense driver would publish for one frame, plus the truth the renderer knows."""

    color: np.ndarray          # HxWx3 uint8 RGB
    depth_mm: np.ndarray       # HxW uint16 millimetres, 0 = no depth
    intrinsics: Intrinsics
    stamp_s: float
    truth: tuple[RenderedObject, ...]


class _Scratch:
    """Reusable buffers handed out as contiguous arrays of any shape. Fresh multi-MB arrays every frame
    cost page faults (the allocator hands big blocks back to the OS) that doubled the render time."""

    def __init__(self) -> None:
        self._buffers: dict[str, np.ndarray] = {}

    def __call__(self, name: str, shape: tuple[int, ...], dtype=np.float32) -> np.ndarray:
        n = int(np.prod(shape))
        dt = np.dtype(dtype)
        buf = self._buffers.get(name)
        if buf is None or buf.dtype != dt or buf.size < n:
            buf = self._buffers[name] = np.empty(max(n, 1), dt)
        return buf[:n].reshape(shape)


def _bilinear(img: np.ndarray, ys: np.ndarray, xs: np.ndarray, scratch: _Scratch, tag: str) -> np.ndarray:
    """Sample ``img`` (HxWxC) at the grid ys x xs (continuous pixel-centre coordinates, clamped).

    The result lives in ``scratch`` under ``tag``: valid until the next call with the same tag."""
    h, w, c = img.shape
    ys = np.clip(ys, 0.0, h - 1.0)
    xs = np.clip(xs, 0.0, w - 1.0)
    y0, x0 = ys.astype(np.intp), xs.astype(np.intp)
    y1, x1 = np.minimum(y0 + 1, h - 1), np.minimum(x0 + 1, w - 1)
    wy = (ys - y0).astype(np.float32)[:, None, None]
    wx = (xs - x0).astype(np.float32)[None, :, None]
    oh, ow = ys.size, xs.size
    top = np.take(img, y0, axis=0, out=scratch(tag + "top", (oh, w, c)), mode="clip")
    rows = np.take(img, y1, axis=0, out=scratch(tag + "rows", (oh, w, c)), mode="clip")
    rows -= top
    rows *= wy
    rows += top  # top + (bottom - top) * wy
    flat = rows.reshape(oh, w * c)  # gathering flat columns is ~2x faster than (h, w, c) takes
    lanes = np.arange(c)
    left = np.take(flat, (x0[:, None] * c + lanes).ravel(), axis=1, out=scratch(tag + "left", (oh, ow * c)),
                   mode="clip").reshape(oh, ow, c)
    out = np.take(flat, (x1[:, None] * c + lanes).ravel(), axis=1, out=scratch(tag + "out", (oh, ow * c)),
                  mode="clip").reshape(oh, ow, c)
    out -= left
    out *= wx
    out += left
    return out


class SyntheticCamera:
    """Renders ``RgbdFrame`` values. One instance = one camera with its own random stream (``seed``).

    Depth model (metres): z + N(0, (noise_coeff_per_m * z^2)^2), quantised to mm; 0 where the pixel
    drops out (``dropout_fraction``), sits on a depth edge (``edge_dropout``), lies in the left occlusion
    band (``baseline_m``) or falls outside [min_depth_m, max_depth_m]. 0.001 per m is a well-textured
    scene; a stock D435 (subpixel 0.08, 50 mm baseline) is nearer 0.004. One ``render`` at a time per
    instance (scratch buffers are reused); the returned arrays are the caller's.
    """

    def __init__(self, width: int = 640, height: int = 480, hfov_deg: float = 55.0, *, seed: int = 0,
                 wall_depth_m: float = 8.0, camera_height_m: Optional[float] = None,
                 noise_coeff_per_m: float = 0.001, dropout_fraction: float = 0.01, edge_dropout: float = 0.5,
                 baseline_m: float = 0.05, min_depth_m: float = 0.2, max_depth_m: float = 10.0,
                 color_noise: float = 2.0) -> None:
        if width < 8 or height < 8 or not 1.0 < hfov_deg < 170.0:
            raise ValueError(f"camera: need width, height >= 8 and 1 < hfov_deg < 170, got {width}x{height}, {hfov_deg}")
        if wall_depth_m <= 0 or not 0 <= dropout_fraction < 1 or not 0 <= edge_dropout <= 1:
            raise ValueError("camera: wall_depth_m > 0, 0 <= dropout_fraction < 1, 0 <= edge_dropout <= 1")
        self.width, self.height = int(width), int(height)
        fx = (self.width / 2.0) / math.tan(math.radians(hfov_deg) / 2.0)
        self.intrinsics = Intrinsics(fx, fx, (self.width - 1) / 2.0, (self.height - 1) / 2.0, self.width, self.height)
        self.wall_depth_m = float(wall_depth_m)
        self.noise_coeff_per_m = float(noise_coeff_per_m)
        self.dropout_fraction = float(dropout_fraction)
        self.edge_dropout = float(edge_dropout)
        self.baseline_m = float(baseline_m)
        self.min_depth_m, self.max_depth_m = float(min_depth_m), float(max_depth_m)
        self.color_noise = float(color_noise)
        self._rng = np.random.default_rng(seed)
        self._scratch = _Scratch()
        n = self.width * self.height
        bank_rng = np.random.default_rng(seed + 7919)
        self._gauss = bank_rng.standard_normal(2 * n, dtype=np.float32)
        self._uniform = bank_rng.integers(0, 65536, 2 * n, dtype=np.uint16)
        self._bg_color, self._bg_depth = self._background(camera_height_m, bank_rng)
        # A few noisy copies of the empty scene, drawn once: a frame starts from one of them and redoes
        # the noise only where objects are (rendering cost follows the objects' area, not the frame's).
        no_holes = np.zeros(self._bg_depth.shape, bool)
        self._bg_rgb, self._bg_mm = [], []
        for _ in range(BACKGROUND_VARIANTS):
            noisy = self._bg_color + self.color_noise * self._bank(self._gauss)[:, :, None]
            self._bg_rgb.append(np.clip(noisy + 0.5, 0.0, 255.0).astype(np.uint8))
            mm = np.empty(self._bg_depth.shape, np.uint16)
            self._depth_faults(self._bg_depth, no_holes, self._bank(self._gauss), self._bank(self._uniform), mm)
            self._bg_mm.append(mm)

    # -- the static background ------------------------------------------------------------------------
    def _background(self, camera_height_m: Optional[float], rng) -> tuple[np.ndarray, np.ndarray]:
        """A lit grey wall at ``wall_depth_m`` (soft vertical gradient, faint texture), a darker floor."""
        h, w = self.height, self.width
        k = self.intrinsics
        v = np.arange(h, dtype=np.float32)[:, None]
        shade = 150.0 + 40.0 * (1.0 - v / h) + 6.0 * rng.standard_normal((h, w), dtype=np.float32)
        color = np.repeat(shade[:, :, None], 3, axis=2) * np.array([1.0, 0.98, 0.94], np.float32)
        depth = np.full((h, w), self.wall_depth_m, np.float32)
        if camera_height_m is not None and camera_height_m > 0:
            below = (v - k.cy) > 0.5
            z_floor = np.where(below, camera_height_m * k.fy / np.maximum(v - k.cy, 0.5), np.inf)
            floor = np.broadcast_to(z_floor < self.wall_depth_m, (h, w))
            depth = np.where(floor, np.broadcast_to(z_floor, (h, w)), depth).astype(np.float32)
            floor_shade = 90.0 + 30.0 * (v / h) + 5.0 * rng.standard_normal((h, w), dtype=np.float32)
            color = np.where(floor[:, :, None], floor_shade[:, :, None] * np.array([0.9, 0.85, 0.8], np.float32), color)
        return color.astype(np.float32), depth

    # -- projection -------------------------------------------------------------------------------------
    def project(self, p_cam: Vec3) -> tuple[float, float]:
        """Pinhole projection of an optical-frame point to pixel (u, v) (pixel centres at integers)."""
        k = self.intrinsics
        return k.fx * p_cam[0] / p_cam[2] + k.cx, k.fy * p_cam[1] / p_cam[2] + k.cy

    def _extent(self, sprite: Sprite, p: Vec3, height_m: float):
        """Continuous pixel rect of a billboard and the integer pixels whose centres it covers."""
        k = self.intrinsics
        width_m = height_m * sprite.aspect
        u_left = k.cx + k.fx * (p[0] - width_m / 2.0) / p[2]
        v_top = k.cy + k.fy * (p[1] - height_m / 2.0) / p[2]
        sprite_h, sprite_w = sprite.size_px
        scale = k.fy * height_m / p[2] / sprite_h  # frame px per sprite px
        u_right = u_left + scale * sprite_w
        v_bottom = v_top + k.fy * height_m / p[2]
        u0, u1 = max(0, math.ceil(u_left)), min(self.width, math.ceil(u_right))
        v0, v1 = max(0, math.ceil(v_top)), min(self.height, math.ceil(v_bottom))
        return u_left, v_top, scale, u0, u1, v0, v1

    def _bank(self, bank: np.ndarray) -> np.ndarray:
        n = self.width * self.height
        off = int(self._rng.integers(0, n))
        return bank[off:off + n].reshape(self.height, self.width)

    # -- one frame --------------------------------------------------------------------------------------
    def render(self, objects: Sequence[SceneObject], pose: Optional[CameraPose] = None,
               stamp_s: float = 0.0) -> RgbdFrame:
        """Render ``objects`` (optical frame, or world frame when ``pose`` is given) into one frame."""
        placed = self._place(objects, pose)
        variant = int(self._rng.integers(0, BACKGROUND_VARIANTS))
        rgb = self._bg_rgb[variant].copy()
        sc = self._scratch
        z = sc("z", self._bg_depth.shape)
        np.copyto(z, self._bg_depth)
        ids = sc("ids", z.shape, np.int16)
        ids.fill(-1)
        rects = [None] * len(placed)
        color_noise = self._bank(self._gauss)
        for i in sorted(range(len(placed)), key=lambda j: -placed[j][0][2]):  # far to near: painter's order
            rects[i] = self._paint(i, *placed[i], rgb, z, ids, color_noise)
        truth, holes, dirty = self._truth_and_shadows(placed, rects, ids, z)
        depth_mm = self._bg_mm[variant].copy()
        if dirty is not None:
            u0, u1, v0, v1 = dirty
            window = (slice(v0, v1), slice(u0, u1))
            self._depth_faults(z[window], holes[window], self._bank(self._gauss)[window],
                               self._bank(self._uniform)[window], depth_mm[window])
        return RgbdFrame(rgb, depth_mm, self.intrinsics, float(stamp_s), tuple(truth))

    @staticmethod
    def _place(objects: Sequence[SceneObject], pose: Optional[CameraPose]) -> list:
        """Each object as (optical-frame position, sprite, height in m); ValueError for a bad one."""
        placed = []
        for obj in objects:
            p = pose.to_optical(obj.position_m) if pose is not None else tuple(float(c) for c in obj.position_m)
            if not all(math.isfinite(c) for c in p):
                raise ValueError(f"render: non-finite position {obj.position_m!r} for {obj.class_name}")
            sprite = sprite_for(obj.class_name)
            height = sprite.height_m if obj.height_m is None else float(obj.height_m)
            if height <= 0:
                raise ValueError(f"render: height_m must be > 0, got {height} for {obj.class_name}")
            placed.append((p, sprite, height))
        return placed

    def _paint(self, i: int, p, sprite: Sprite, height: float, rgb: np.ndarray, z: np.ndarray, ids: np.ndarray,
               color_noise: np.ndarray) -> Optional[tuple[int, int, int, int]]:
        """Blend object ``i`` over what is drawn so far (colour, z and id buffers, in place); its pixel
        rectangle (u0, u1, v0, v1), or None when it is behind the lens or outside the image."""
        if p[2] <= 0.05:
            return None  # behind or at the lens
        u_left, v_top, scale, u0, u1, v0, v1 = self._extent(sprite, p, height)
        if u0 >= u1 or v0 >= v1:
            return None
        sc = self._scratch
        level = min(len(sprite.levels) - 1, max(0, int(math.floor(math.log2(1.0 / scale))))) if scale < 1 else 0
        colour_l, alpha_l = sprite.levels[level]
        s = scale * (2 ** level)  # frame px per level px
        ys = (np.arange(v0, v1, dtype=np.float64) - v_top) / s - 0.5
        xs = (np.arange(u0, u1, dtype=np.float64) - u_left) / s - 0.5
        hw = (v1 - v0, u1 - u0)
        a = _bilinear(alpha_l, ys, xs, sc, "a_")
        premult = _bilinear(colour_l, ys, xs, sc, "c_")
        in_front = np.greater(z[v0:v1, u0:u1], p[2], out=sc("front", hw, bool))  # z-test vs the background
        if not in_front.all():
            a *= in_front[:, :, None]
            premult *= in_front[:, :, None]
        # colour = premultiplied sprite + (1 - a) * what is behind + a * sensor noise
        out = sc("mix", (*hw, 3))
        np.copyto(out, rgb[v0:v1, u0:u1])  # uint8 -> float32 first: a mixed-type multiply is 3x slower
        out *= np.subtract(1.0, a, out=sc("inv", a.shape))
        out += premult
        if self.color_noise > 0:
            noise = np.multiply(a, color_noise[v0:v1, u0:u1, None], out=sc("noise", a.shape))
            noise *= self.color_noise
            out += noise
        out += 0.5
        np.clip(out, 0.0, 255.0, out=out)
        rgb[v0:v1, u0:u1] = out  # truncation after +0.5: rounding
        mask = np.greater(a[:, :, 0], 0.5, out=sc("mask", hw, bool))
        np.copyto(z[v0:v1, u0:u1], np.float32(p[2]), where=mask)
        np.copyto(ids[v0:v1, u0:u1], np.int16(i), where=mask)
        return (u0, u1, v0, v1)

    def _truth_and_shadows(self, placed, rects, ids, z):
        """Visible boxes from the id buffer; the occlusion band left of each object (depth holes); the
        window (u0, u1, v0, v1) that holds every object, its band and a 1 px margin (None = no object)."""
        holes = self._scratch("holes", z.shape, bool)
        holes.fill(False)
        truth = []
        dirty = None
        fb = self.intrinsics.fx * self.baseline_m
        for i, (p, sprite, _) in enumerate(placed):
            if rects[i] is None:
                truth.append(RenderedObject(sprite.class_name, p, None, 0))
                continue
            u0, u1, v0, v1 = rects[i]
            mine = ids[v0:v1, u0:u1] == i
            n = int(np.count_nonzero(mine))
            box = None
            if n:
                rr = np.flatnonzero(mine.any(axis=1))
                cc = np.flatnonzero(mine.any(axis=0))
                box = Box.from_corners(float(u0 + cc[0]), float(v0 + rr[0]),
                                       float(u0 + cc[-1] + 1), float(v0 + rr[-1] + 1))
                band = int(round(fb * (1.0 / p[2] - 1.0 / self.wall_depth_m)))
                win = (max(0, u0 - max(band, 0) - 1), min(self.width, u1 + 1), max(0, v0 - 1), min(self.height, v1 + 1))
                dirty = win if dirty is None else (min(dirty[0], win[0]), max(dirty[1], win[1]),
                                                   min(dirty[2], win[2]), max(dirty[3], win[3]))
                if band > 0:
                    # pixel j is shadowed if a mask pixel lies in (j, j + band]: a running max (O(n))
                    b0 = max(0, u0 - band)
                    ext = np.zeros((v1 - v0, u1 - b0 + 1), np.uint8)
                    ext[:, u0 - b0:u1 - b0] = mine
                    ahead = maximum_filter1d(ext, size=band, axis=1, origin=-(band // 2), mode="constant")[:, 1:]
                    behind = z[v0:v1, b0:u1] > p[2] + 0.05
                    holes[v0:v1, b0:u1] |= (ahead > 0) & behind
            truth.append(RenderedObject(sprite.class_name, p, box, n))
        return truth, holes, dirty

    def _depth_faults(self, z: np.ndarray, holes: np.ndarray, gauss: np.ndarray, u: np.ndarray,
                      out: np.ndarray) -> None:
        """Noise, dropout, edge holes and range limits: metres float32 -> uint16 millimetres into ``out``.

        ``gauss`` (N(0, 1)) and ``u`` (uniform uint16) are random fields of z's shape."""
        sc = self._scratch
        shape = z.shape
        edge = sc("edge", shape, bool)
        edge.fill(False)
        for axis in (0, 1):
            a = z[1:] if axis == 0 else z[:, 1:]
            b = z[:-1] if axis == 0 else z[:, :-1]
            d = np.abs(np.subtract(a, b, out=sc("dz", a.shape)), out=sc("dz", a.shape))
            m = np.minimum(a, b, out=sc("mz", a.shape))
            m *= 0.05
            jump = np.greater(d, m, out=sc("jump", a.shape, bool))  # |dz| > 5 % of the nearer side
            if axis == 0:
                edge[1:] |= jump
                edge[:-1] |= jump
            else:
                edge[:, 1:] |= jump
                edge[:, :-1] |= jump
        drop = np.less(u, int(self.dropout_fraction * 65536), out=sc("drop", shape, bool))
        drop |= holes
        flag = np.greater(u, 65535 - int(self.edge_dropout * 65536), out=sc("flag", shape, bool))
        flag &= edge
        drop |= flag
        # z_noisy = z + (k z^2) n
        noisy = np.multiply(z, z, out=sc("noisy", shape))
        noisy *= self.noise_coeff_per_m
        noisy *= gauss
        noisy += z
        drop |= np.less(noisy, self.min_depth_m, out=flag)
        drop |= np.greater(noisy, self.max_depth_m, out=flag)
        noisy *= 1000.0
        np.rint(noisy, out=noisy)
        np.copyto(noisy, 0.0, where=drop)
        np.copyto(out, noisy, casting="unsafe")
