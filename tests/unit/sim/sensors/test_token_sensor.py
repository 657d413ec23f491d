"""The token-level sensor: field of view, frames, range-dependent noise, misses, false positives."""
import dataclasses
import math

import numpy as np
import pytest

from perception.types import OdomSample, Token
from sim.sensors.token_sensor import CameraMount, SensorNoise, TokenSensor
from sim.world.actors import ActorState
from sim.world.world import RobotTruth
from supervisor.config import CameraConfig

ROBOT = RobotTruth(0.0, 0.0, 0.0, 0.0)
ODOM = OdomSample(0.0, 0.0, 0.0, 0.0)


def person(x, y, name="p", appearance=100):
    return ActorState(name, "person", 0.25, 1.7, (x, y), (0.0, 0.0), appearance)


def perfect(**kw):
    return TokenSensor(CameraMount(**kw), SensorNoise.perfect(), np.random.default_rng(0))


def test_an_object_ahead_gives_one_token_in_both_frames():
    s = perfect()
    (tok,) = s.observe(ROBOT, ODOM, [person(3.0, 0.0)], stamp_s=1.25)
    assert isinstance(tok, Token) and tok.class_name == "person" and tok.stamp_s == 1.25
    x, y, z = tok.position_cam
    assert (x, z) == pytest.approx((0.0, 3.0), abs=1e-9)
    assert tok.position[:2] == pytest.approx((3.0, 0.0), abs=1e-9)
    # Box: the person's 0.5 m width and 1.7 m height at 3 m, clipped at the image top.
    k = s.mount.intrinsics
    assert tok.box.w == pytest.approx(k.fx * 0.5 / 3.0)
    assert tok.box.cx == pytest.approx(k.cx)
    assert tok.hist_peak == 100 and tok.valid_points > 0 and tok.hist_sum == tok.valid_points
    assert 0 < tok.position[2] < 1.7


@pytest.mark.parametrize("xy", [(-2.0, 0.0), (7.0, 0.0), (0.2, 0.0), (2.0, 2.5)])
def test_outside_the_field_of_view_or_range_is_not_seen(xy):
    # behind; beyond 6 m; nearer than 0.3 m; 51 deg off the axis (half FoV is 43.5 deg)
    assert perfect().observe(ROBOT, ODOM, [person(*xy)], 0.0) == ()


@pytest.mark.parametrize("xy, seen", [((3.0, 0.0), True), ((3.0, 2.5), True), ((2.0, 2.5), False), ((6.5, 0.0), False),
                                      ((-1.0, 0.0), False)])
def test_in_view_is_the_field_of_view_and_range_geometry(xy, seen):
    assert CameraMount().in_view(ROBOT, person(*xy)) is seen
    assert bool(perfect().observe(ROBOT, ODOM, [person(*xy)], 0.0)) is seen


def test_the_mount_and_the_robot_pose_move_the_view():
    turned = RobotTruth(0.0, 1.0, 1.0, math.pi / 2)
    (tok,) = perfect().observe(turned, OdomSample(0.0, 1.0, 1.0, math.pi / 2), [person(1.0, 4.0)], 0.0)
    assert tok.position_cam[2] == pytest.approx(3.0) and tok.position[:2] == pytest.approx((1.0, 4.0))
    # A camera mounted looking left sees what is to the robot's left.
    left = perfect(rpy_rad=(0.0, 0.0, math.pi / 2))
    assert left.observe(ROBOT, ODOM, [person(0.0, 3.0)], 0.0)
    assert not left.observe(ROBOT, ODOM, [person(3.0, 0.0)], 0.0)
    m = CameraMount.from_config(CameraConfig(max_range_m=4.0))
    assert m.max_range_m == 4.0 and m.translation_m == (0.0, 0.0, 0.5)


def test_odom_positions_use_the_odometry_pose():
    """Drifted odometry (1 m off in x) shifts the odom-frame token by the same 1 m; the camera frame is unchanged."""
    s = perfect()
    (a,) = s.observe(ROBOT, ODOM, [person(3.0, 0.5)], 0.0)
    (b,) = s.observe(ROBOT, OdomSample(0.0, 1.0, 0.0, 0.0), [person(3.0, 0.5)], 0.0)
    assert b.position_cam == a.position_cam
    assert b.position[0] - a.position[0] == pytest.approx(1.0)


def test_surface_bias_puts_the_point_on_the_front_of_the_object():
    s = TokenSensor(CameraMount(), dataclasses.replace(SensorNoise.perfect(), surface_bias=True))
    (tok,) = s.observe(ROBOT, ODOM, [person(3.0, 0.0)], 0.0)
    assert tok.position[0] == pytest.approx(3.0 - 0.5 * 0.25)


def test_noise_grows_with_range():
    noise = SensorNoise(detect_prob=1.0, far_detect_prob=1.0, false_positive_rate=0.0, surface_bias=False)
    s = TokenSensor(CameraMount(), noise, np.random.default_rng(1))
    spread = {}
    for r in (1.0, 5.0):
        pts = np.array([s.observe(ROBOT, ODOM, [person(r, 0.0)], 0.0)[0].position[:2] for _ in range(400)])
        spread[r] = pts.std(axis=0)
        assert pts.mean(axis=0) == pytest.approx((r, 0.0), abs=0.03)
    assert spread[5.0][0] > 3 * spread[1.0][0]
    assert spread[5.0][0] == pytest.approx(noise.sigmas(5.0, 1, 1)[2], rel=0.2)


def test_misses_and_false_positives_follow_their_rates():
    noise = SensorNoise(detect_prob=0.8, far_detect_prob=0.8, false_positive_rate=0.5)
    s = TokenSensor(CameraMount(), noise, np.random.default_rng(2))
    hits = fps = 0
    for _ in range(2000):
        s.observe(ROBOT, ODOM, [person(2.0, 0.0)], 0.0)
        hits += s.last_sources.count("p")
        fps += s.last_sources.count(None)
    assert hits / 2000 == pytest.approx(0.8, abs=0.04)
    assert fps / 2000 == pytest.approx(0.5, abs=0.06)


def test_a_person_right_behind_another_is_occluded():
    s = perfect()
    toks = s.observe(ROBOT, ODOM, [person(4.0, 0.05, "far"), person(2.0, 0.0, "near")], 0.0)
    assert s.last_sources == ("near",) and len(toks) == 1
    s.observe(ROBOT, ODOM, [person(4.0, 1.2, "far"), person(2.0, 0.0, "near")], 0.0)
    assert sorted(s.last_sources) == ["far", "near"]


def test_same_seed_same_tokens():
    def frames(seed):
        s = TokenSensor(rng=np.random.default_rng(seed))
        return [s.observe(ROBOT, ODOM, [person(3.0, 0.3), person(4.0, -1.0, "q")], t) for t in range(20)]
    assert frames(5) == frames(5) and frames(5) != frames(6)


def test_bad_mount_or_noise_is_rejected():
    with pytest.raises(ValueError):
        CameraMount(hfov_deg=190.0)
    with pytest.raises(ValueError):
        CameraMount(min_range_m=5.0, max_range_m=4.0)
    with pytest.raises(ValueError):
        SensorNoise(detect_prob=1.5)
