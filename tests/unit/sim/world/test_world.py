"""The simulated robot: unicycle limits, navigator on the office circuit, odometry noise and drift."""
import math

import numpy as np
import pytest

from sim.bench.baselines import PassThrough
from sim.runner import RunConfig, run
from sim.world.actors import StaticObject
from sim.world.navigator import OFFICE_LOOP, Navigator, Route
from sim.world.odometry import Odometry, OdometryNoise
from sim.world.scenarios import Scenario
from sim.world.world import Cmd, RobotLimits, RobotTruth, Unicycle, World, start_pose, wrap_angle

LIMITS = RobotLimits()


def test_unicycle_respects_speed_acceleration_and_yaw_limits():
    rng = np.random.default_rng(3)
    robot = Unicycle(LIMITS, start_pose())
    dt = 0.01
    prev = robot.state
    for _ in range(3000):
        cmd = Cmd(float(rng.uniform(-3, 3)), float(rng.uniform(-5, 5)))
        s = robot.step(cmd, dt)
        assert -LIMITS.max_reverse_mps - 1e-12 <= s.v_mps <= LIMITS.max_speed_mps + 1e-12
        assert abs(s.w_radps) <= LIMITS.max_yaw_rate_radps + 1e-12
        assert abs(s.v_mps - prev.v_mps) <= max(LIMITS.max_accel_mps2, LIMITS.max_decel_mps2) * dt + 1e-12
        assert abs(s.w_radps - prev.w_radps) <= LIMITS.max_yaw_accel_radps2 * dt + 1e-12
        # Speeding up is bounded by the (smaller) acceleration, not the braking limit.
        if s.v_mps * prev.v_mps >= 0 and abs(s.v_mps) > abs(prev.v_mps):
            assert abs(s.v_mps) - abs(prev.v_mps) <= LIMITS.max_accel_mps2 * dt + 1e-12
        prev = s


def test_unicycle_brakes_at_the_decel_limit_and_treats_nan_as_zero():
    robot = Unicycle(LIMITS, RobotTruth(0.0, 0.0, 0.0, 0.0, 1.0, 0.5))
    s = robot.step(Cmd(float("nan"), 0.5), 0.1)
    assert s.v_mps == pytest.approx(1.0 - LIMITS.max_decel_mps2 * 0.1)
    assert s.w_radps == pytest.approx(0.5 - LIMITS.max_yaw_accel_radps2 * 0.1)
    with pytest.raises(ValueError):
        robot.step(Cmd(0.1, 0.0), 0.0)


def test_constant_command_traces_a_circle_of_radius_v_over_w():
    robot = Unicycle(LIMITS, RobotTruth(0.0, 0.0, 0.0, 0.0, 0.5, 0.5))
    pts = [(robot.step(Cmd(0.5, 0.5), 0.01).x, robot.state.y) for _ in range(1300)]
    r = np.hypot(np.array(pts)[:, 0] - 0.0, np.array(pts)[:, 1] - 1.0)
    assert np.allclose(r, 1.0, atol=1e-9)


def test_wrap_angle():
    assert wrap_angle(3 * math.pi) == pytest.approx(math.pi)
    assert wrap_angle(-math.pi / 2 - 2 * math.pi) == pytest.approx(-math.pi / 2)


def _distance_to_polyline(points: np.ndarray, xy: np.ndarray) -> np.ndarray:
    best = np.full(len(xy), np.inf)
    for a, b in zip(points, points[1:]):
        ab = b - a
        u = np.clip(((xy - a) @ ab) / (ab @ ab), 0, 1)
        best = np.minimum(best, np.hypot(*(a + u[:, None] * ab - xy).T))
    return best


def test_navigator_completes_the_office_circuit_with_pass_through():
    route = Route.loop(OFFICE_LOOP)
    log = run(Scenario("loop", "", False, (), route=route, duration_s=200.0), PassThrough(), RunConfig(seed=0))
    assert log.finished_t_s is not None
    # 36 m at 0.5 m/s is 72 s; corners and the final approach cost a few seconds at most.
    assert 70.0 < log.finished_t_s < 80.0
    assert math.hypot(log.robot[-1, 0], log.robot[-1, 1]) < 0.2
    cross_track = _distance_to_polyline(route.points, log.robot[:, :2])
    assert cross_track.max() < 0.35  # pure pursuit cuts the corners a little, never more
    cruising = np.abs(log.robot[:, 3] - 0.5) < 1e-6
    assert cruising.mean() > 0.7
    assert np.all(np.abs(log.robot[:, 3]) <= LIMITS.max_speed_mps)


def test_navigator_requests_zero_after_the_goal():
    nav = Navigator(Route([(0.0, 0.0), (1.0, 0.0)]))
    assert nav.command(RobotTruth(5.0, 0.95, 0.0, 0.0)).is_zero()
    assert nav.finished and nav.finished_t_s == 5.0
    assert nav.command(RobotTruth(6.0, 0.0, 0.0, 0.0)).is_zero()


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_odometry_drift_is_real_and_bounded(seed):
    log = run(Scenario("loop", "", False, (), route=Route.loop(OFFICE_LOOP), duration_s=200.0), PassThrough(),
              RunConfig(seed=seed))
    err = np.hypot(*(log.odom[:, :2] - log.robot[:, :2]).T)
    travelled = np.hypot(*np.diff(log.robot[:, :2], axis=0).T).sum()
    assert err.max() < 0.03 * travelled  # wheel odometry: a few percent of the distance at worst
    assert err[-1] > 1e-3  # and it does drift


def test_perfect_odometry_follows_the_truth():
    robot = Unicycle(LIMITS, start_pose())
    odo = Odometry(robot.state, OdometryNoise.perfect(), np.random.default_rng(0))
    for k in range(500):
        s = odo.update(robot.step(Cmd(0.5, 0.4 * math.sin(k / 50)), 0.01))
    t = robot.state
    assert (s.x, s.y, s.yaw, s.stamp_s) == pytest.approx((t.x, t.y, t.yaw, t.t_s), abs=1e-9)


def test_odometry_twist_noise_has_the_configured_spread():
    noise = OdometryNoise(wheel_sigma_mps=0.01, scale_sigma=0.0, yaw_bias_sigma_radps=0.0)
    odo = Odometry(start_pose(), noise, np.random.default_rng(1))
    v = np.array([odo.measure(RobotTruth(0.0, 0, 0, 0, 0.5, 0.0)) for _ in range(4000)])
    # v = (l + r) / 2 -> sigma / sqrt(2); w = (r - l) / b -> sigma * sqrt(2) / b
    assert v[:, 0].std() == pytest.approx(0.01 / math.sqrt(2), rel=0.1)
    assert v[:, 1].std() == pytest.approx(0.01 * math.sqrt(2) / noise.track_width_m, rel=0.1)
    assert v[:, 0].mean() == pytest.approx(0.5, abs=1e-3)


def test_world_reports_actor_truth_and_rejects_duplicate_names():
    chair = StaticObject("chair", "chair", (2.0, 1.0))
    world = World(LIMITS, start_pose(), [chair])
    (s,) = world.actors_at(3.0)
    assert s.position == (2.0, 1.0) and s.velocity == (0.0, 0.0) and s.radius_m == 0.3
    with pytest.raises(ValueError):
        World(LIMITS, start_pose(), [chair, StaticObject("chair", "bottle", (0.0, 0.0))])


def test_bad_configuration_is_rejected():
    with pytest.raises(ValueError):
        RobotLimits(max_speed_mps=-1.0)
    with pytest.raises(ValueError):
        Route([(0.0, 0.0)])
    with pytest.raises(ValueError):
        Route([(0.0, 0.0), (0.0, 0.0)])
    with pytest.raises(ValueError):
        RunConfig(dt_s=0.0)


def test_navigator_turns_on_the_spot_when_facing_away_then_drives():
    route = Route([(0.0, 0.0), (4.0, 0.0)])
    sc = Scenario("back", "", False, (), route=route, start=start_pose(yaw=math.pi), duration_s=30.0)
    log = run(sc, PassThrough(), RunConfig(seed=0))
    assert log.requested[0, 0] == 0.0 and log.requested[0, 1] != 0.0  # rotate first
    assert log.finished_t_s is not None and log.robot[-1, 0] == pytest.approx(4.0, abs=0.2)
    assert np.all(log.robot[:, 0] > -0.5)  # never drove off backwards
