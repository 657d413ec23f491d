"""Egomotion: pose history, interpolation at the image stamp, jump detection, camera -> odom points.

The required test (SPEC 3.1): a static object seen from a robot driving at 0.5 m/s and turning at
0.5 rad/s reads < 0.1 m/s once tokens go through the pose at the image stamp, and the naive "latest
pose" reading does not.
"""
import math
from dataclasses import astuple

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from perception.egomotion import CameraExtrinsic, Egomotion, OdomStatus, base_to_odom, rotation_rpy
from perception.types import OdomSample, RobotState


def _ego(**kw) -> Egomotion:
    return Egomotion(**kw)


# --- history and interpolation ------------------------------------------------------------------------

def test_interpolates_position_yaw_and_speeds():
    ego = _ego()
    assert ego.add(OdomSample(10.0, 0.0, 0.0, 0.0, 0.2, 0.0)) is OdomStatus.FIRST
    assert ego.add(OdomSample(10.1, 0.1, 0.2, 0.2, 0.4, 0.2)) is OdomStatus.OK
    p = ego.pose_at(10.025)
    assert astuple(p) == pytest.approx((0.025, 0.05, 0.05, 0.25, 0.05, 10.025))
    assert ego.pose_at(10.0).x == 0.0 and ego.pose_at(10.1).x == pytest.approx(0.1)


@pytest.mark.parametrize("yaw_a, yaw_b, expected", [
    (3.1, -3.1, math.pi),            # across +-pi the short way, not through 0
    (-3.1, 3.1, math.pi),
    (0.1, -0.1, 0.0),
    (2 * math.pi + 0.1, 0.3, 0.2),   # unwrapped input
])
def test_yaw_interpolates_along_the_shorter_arc(yaw_a, yaw_b, expected):
    ego = _ego()
    ego.add(OdomSample(0.0, 0.0, 0.0, yaw_a))
    ego.add(OdomSample(0.02, 0.0, 0.0, yaw_b))
    yaw = ego.pose_at(0.01).yaw
    assert math.cos(yaw - expected) == pytest.approx(1.0, abs=1e-9)
    assert -math.pi <= yaw <= math.pi


def test_stamp_outside_history_is_none_never_latest():
    ego = _ego(history_s=1.0, newest_tolerance_s=0.001)
    assert ego.pose_at(0.0) is None                        # empty
    for k in range(151):                                   # 0 .. 3 s at 50 Hz
        ego.add(OdomSample(k * 0.02, k * 0.01, 0.0, 0.0, 0.5))
    oldest, newest = ego.span_s
    assert newest == pytest.approx(3.0) and oldest >= 2.0 - 1e-9
    assert ego.pose_at(1.5) is None                        # pruned: older than history_s
    assert ego.pose_at(newest + 0.0005).x == pytest.approx(1.5)   # inside the newest-end tolerance
    assert ego.pose_at(newest + 0.002) is None             # a future stamp is not "latest"
    assert ego.pose_at(2.5) is not None
    with pytest.raises(ValueError):
        ego.pose_at(float("nan"))


def test_lvs_avs_are_latest_speeds():
    ego = _ego()
    assert ego.lvs_mps is None and ego.avs_radps is None and ego.latest is None
    ego.add(OdomSample(1.0, 0, 0, 0, 0.3, 0.1))
    ego.add(OdomSample(1.02, 0.006, 0, 0.002, 0.35, -0.2))
    assert (ego.lvs_mps, ego.avs_radps) == (0.35, -0.2)
    assert ego.latest.stamp_s == 1.02


# --- resets ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("nxt, status", [
    (OdomSample(1.02, 0.01, 0.0, 0.0), OdomStatus.OK),
    (OdomSample(1.02, 5.0, 0.0, 0.0), OdomStatus.JUMP),         # teleport
    (OdomSample(1.02, 0.0, 0.0, 1.5), OdomStatus.JUMP),         # yaw flip
    (OdomSample(0.5, 0.0, 0.0, 0.0), OdomStatus.BACKWARDS),     # clock went back
    (OdomSample(1.0, 0.0, 0.0, 0.0), OdomStatus.DUPLICATE),
    (OdomSample(2.5, 3.0, 0.0, 2.0), OdomStatus.OK),            # a 1.5 s gap may cover 3 m
    (OdomSample(3.5, 0.0, 0.0, 0.0), OdomStatus.GAP),           # silent longer than the 2 s history
])
def test_jump_backwards_and_gap_are_reported(nxt, status):
    ego = _ego(history_s=2.0)
    ego.add(OdomSample(0.98, 0.0, 0.0, 0.0))
    ego.add(OdomSample(1.0, 0.0, 0.0, 0.0))
    got = ego.add(nxt)
    assert got is status
    assert got.reset_needed is (status in (OdomStatus.JUMP, OdomStatus.BACKWARDS, OdomStatus.GAP))
    if got.reset_needed:
        # the history restarts at the new sample: nothing before it is interpolated across the jump
        assert len(ego) == 1 and ego.pose_at(0.99) is None
        assert ego.pose_at(nxt.stamp_s).x == nxt.x


@pytest.mark.parametrize("field", ["stamp_s", "x", "y", "yaw", "v_mps", "w_radps"])
def test_non_finite_odometry_is_rejected(field):
    kw = dict(stamp_s=1.0, x=0.0, y=0.0, yaw=0.0, v_mps=0.0, w_radps=0.0)
    kw[field] = float("nan")
    with pytest.raises(ValueError, match=field):
        _ego().add(OdomSample(**kw))


def test_bad_parameters_are_rejected():
    with pytest.raises(ValueError):
        Egomotion(history_s=0.0)
    with pytest.raises(ValueError):
        Egomotion(max_jump_m=float("inf"))
    with pytest.raises(ValueError):
        CameraExtrinsic((0.0, 0.0), (0.0, 0.0, 0.0))


# --- extrinsic ------------------------------------------------------------------------------------------

@pytest.mark.parametrize("p_opt, rpy, expected_base", [
    ((0, 0, 1), (0, 0, 0), (1, 0, 0.5)),          # optical z is forward
    ((1, 0, 0), (0, 0, 0), (0, -1, 0.5)),         # optical x is right
    ((0, 1, 0), (0, 0, 0), (0, 0, -0.5)),         # optical y is down
    ((0, 0, 2), (0, 0.3, 0), (2 * math.cos(0.3), 0, 0.5 - 2 * math.sin(0.3))),  # pitched down
    ((0, 0, 1), (0, 0, math.pi / 2), (0, 1, 0.5)),  # camera looking left
    ((1, 0, 0), (math.pi, 0, 0), (0, 1, 0.5)),     # mounted upside down: image right is robot left
])
def test_optical_to_base_known_points(p_opt, rpy, expected_base):
    ext = CameraExtrinsic((0.0, 0.0, 0.5), rpy)
    assert ext.optical_to_base(p_opt) == pytest.approx(np.array(expected_base), abs=1e-12)


@pytest.mark.parametrize("rpy", [(0, 0, 0), (0.1, -0.2, 0.3), (math.pi, 0.5, -2.0)])
def test_rotations_are_proper(rpy):
    r = CameraExtrinsic((0, 0, 0), rpy).rotation
    assert r @ r.T == pytest.approx(np.eye(3), abs=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0)
    assert rotation_rpy(*rpy) @ np.array([1.0, 0, 0]) == pytest.approx(
        np.array([math.cos(rpy[2]) * math.cos(rpy[1]), math.sin(rpy[2]) * math.cos(rpy[1]), -math.sin(rpy[1])]))


def test_camera_to_odom_is_vectorised_and_uses_the_pose_at_the_stamp():
    ext = CameraExtrinsic((0.2, 0.0, 0.5), (0.0, 0.0, 0.0))
    ego = Egomotion(ext)
    ego.add(OdomSample(0.0, 1.0, 2.0, math.pi / 2))
    ego.add(OdomSample(0.02, 1.0, 2.02, math.pi / 2))
    pts = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 2.0], [0.0, 0.5, 3.0]])
    out = ego.camera_to_odom(pts, 0.01)
    assert out.shape == (3, 3)
    # base (x fwd) -> odom: yaw 90 deg maps base x to odom y
    assert out[0] == pytest.approx([1.0, 2.01 + 1.2, 0.5])
    assert out[1] == pytest.approx([2.0, 2.01 + 2.2, 0.5])
    assert out[2] == pytest.approx([1.0, 2.01 + 3.2, 0.0])
    assert ego.camera_to_odom(pts, 0.5) is None
    assert base_to_odom(np.zeros((0, 3)), RobotState(0, 0, 0)).shape == (0, 3)
    with pytest.raises(ValueError):
        ext.optical_to_base(np.zeros((4, 2)))


# --- the required test ----------------------------------------------------------------------------------

V_MPS, W_RADPS = 0.5, 0.5


def _true_pose(t: float) -> tuple[float, float, float]:
    """Unicycle from the origin: drive at V, turn left at W."""
    yaw = W_RADPS * t
    return (V_MPS / W_RADPS) * math.sin(yaw), (V_MPS / W_RADPS) * (1 - math.cos(yaw)), yaw


def _speeds(stamps: np.ndarray, positions: list, lag: int = 3) -> np.ndarray:
    """Finite-difference ground speed over ``lag`` frames (3 at 30 Hz = the papers' 10 Hz)."""
    p = np.asarray(positions)[:, :2]
    return np.linalg.norm(p[lag:] - p[:-lag], axis=1) / (stamps[lag:] - stamps[:-lag])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_static_object_reads_still_while_robot_drives_and_turns(seed):
    rng = np.random.default_rng(seed)
    ext = CameraExtrinsic((0.2, 0.0, 0.5), (0.0, 0.1, 0.0))   # forward, 0.5 m up, pitched slightly down
    world = np.array([3.0, 2.0, 0.8])                          # a static chair in odom
    # odometry at 50 Hz with small noise (0.5 mm, 0.3 mrad)
    odom = []
    for t in np.arange(0.0, 3.0, 0.02):
        x, y, yaw = _true_pose(t)
        odom.append(OdomSample(float(t), x + rng.normal(0, 5e-4), y + rng.normal(0, 5e-4),
                               yaw + rng.normal(0, 3e-4), V_MPS, W_RADPS))
    # camera at 30 Hz; each image reaches the pipeline 22-38 ms after its stamp
    img_stamps = np.arange(0.3, 2.1, 1 / 30)
    ego, i = Egomotion(ext), 0
    interpolated, latest = [], []
    for t_img in img_stamps:
        arrival = t_img + rng.uniform(0.022, 0.038)
        while i < len(odom) and odom[i].stamp_s <= arrival:
            assert not ego.add(odom[i]).reset_needed
            i += 1
        # project the static world point into the camera at the true pose of the image stamp
        x, y, yaw = _true_pose(t_img)
        c, s = math.cos(yaw), math.sin(yaw)
        p_base = np.array([c * (world[0] - x) + s * (world[1] - y), -s * (world[0] - x) + c * (world[1] - y),
                           world[2]])
        p_opt = ext.rotation.T @ (p_base - np.asarray(ext.translation_m))
        assert p_opt[2] > 0.5 and abs(math.atan2(p_opt[0], p_opt[2])) < math.radians(45)  # in view
        interpolated.append(ego.camera_to_odom(p_opt[None], float(t_img))[0])
        latest.append(ext.optical_to_odom(p_opt[None], ego.latest)[0])   # the naive way

    good, naive = _speeds(img_stamps, interpolated), _speeds(img_stamps, latest)
    assert good.max() < 0.1, f"static object reads {good.max():.3f} m/s"
    assert np.abs(np.asarray(interpolated) - world).max() < 0.01
    # the test can fail: the "latest pose" reading of the same frames breaks the bound
    assert naive.max() > 0.1 and naive.max() > 4 * good.max()
    assert np.abs(np.asarray(latest) - world).max() > 0.03


# --- properties -----------------------------------------------------------------------------------------

_steps = st.lists(st.tuples(st.floats(0.005, 0.05), st.floats(-0.05, 0.05), st.floats(-0.05, 0.05),
                            st.floats(-0.2, 0.2)), min_size=2, max_size=40)


@settings(max_examples=60, deadline=None)
@given(_steps, st.floats(-math.pi, math.pi), st.floats(0.0, 1.0))
def test_interpolation_stays_between_neighbours(steps, yaw0, frac):
    ego, t, x, y, yaw = Egomotion(), 100.0, 0.0, 0.0, yaw0
    samples = [OdomSample(t, x, y, yaw)]
    ego.add(samples[0])
    for dt, dx, dy, dyaw in steps:
        t, x, y, yaw = t + dt, x + dx, y + dy, yaw + dyaw
        samples.append(OdomSample(t, x, y, yaw))
        assert ego.add(samples[-1]) is OdomStatus.OK
    for a, b in zip(samples, samples[1:]):
        assert ego.pose_at(a.stamp_s).x == pytest.approx(a.x)
        p = ego.pose_at(a.stamp_s + frac * (b.stamp_s - a.stamp_s))
        assert min(a.x, b.x) - 1e-9 <= p.x <= max(a.x, b.x) + 1e-9
        assert min(a.y, b.y) - 1e-9 <= p.y <= max(a.y, b.y) + 1e-9
        # yaw lies on the short arc from a to b
        assert abs(math.remainder(p.yaw - a.yaw, 2 * math.pi)) <= abs(b.yaw - a.yaw) + 1e-9
    assert ego.pose_at(samples[0].stamp_s - 1e-6) is None
    assert ego.pose_at(samples[-1].stamp_s + 0.01) is None
