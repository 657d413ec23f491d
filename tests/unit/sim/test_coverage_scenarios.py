"""Where no camera sees, in the simulator: a rear camera, Nav2's behaviours, and the two coverage scenarios through
the bench's own path (the real stack, one camera and two)."""
import math

import pytest

from sim.bench import suite
from sim.runner import RunConfig, run
from sim.bench.baselines import PassThrough
from sim.sensors.token_sensor import CameraMount
from sim.world import scenarios
from sim.world.actors import ActorState
from sim.world.navigator import Scripted, back_up, spin
from sim.world.world import RobotTruth
from supervisor.config import Config


def test_the_rear_mount_sees_behind_and_not_ahead():
    rear = CameraMount().facing_back()
    assert rear.rpy_rad[2] == pytest.approx(math.pi) and rear.half_fov_rad == pytest.approx(math.radians(43.5))
    here = RobotTruth(0.0, 0.0, 0.0, 0.0)
    person = lambda x: ActorState("p", "person", 0.25, 1.7, (x, 0.0), (0.0, 0.0), 100)
    assert rear.in_view(here, person(-2.0)) and not rear.in_view(here, person(2.0))
    assert CameraMount().in_view(here, person(2.0)) and not CameraMount().in_view(here, person(-2.0))


def test_behaviours_back_up_and_spin_by_the_true_pose_then_stop():
    nav = Scripted((back_up(0.5, 0.15), spin(math.pi / 2, 0.5)))
    assert nav.command(RobotTruth(0.0, 0.0, 0.0, 0.0)).v_mps == -0.15
    assert nav.command(RobotTruth(1.0, -0.5, 0.0, 0.0)).w_radps == 0.5      # backed up 0.5 m: now the spin
    assert nav.command(RobotTruth(2.0, -0.5, 0.0, 1.0)).w_radps == 0.5
    assert nav.command(RobotTruth(3.0, -0.5, 0.0, math.pi / 2 + 0.01)).is_zero() and nav.finished
    with pytest.raises(ValueError):
        back_up(0.0, 0.15)


def test_two_cameras_config_keeps_the_front_and_adds_the_rear_facing_back():
    two = suite.with_rear_camera(Config())
    front, rear = two.camera_sources()
    assert (front.name, rear.name) == ("front", "rear")
    assert tuple(front.translation_m) == tuple(Config().camera.translation_m)
    assert rear.rpy_rad[2] == pytest.approx(math.pi) and rear.color_topic != front.color_topic


def test_the_rear_sensor_leaves_the_front_streams_of_a_run_as_they_were():
    """The front camera's tokens and the odometry of a run are the same with or without a rear camera."""
    sc = scenarios.get("head_on")
    a = run(sc, PassThrough(), RunConfig(seed=3, duration_s=5.0))
    b = run(sc, PassThrough(), RunConfig(seed=3, duration_s=5.0, rear_mount=CameraMount().facing_back()))
    assert (a.odom == b.odom).all() and (a.frame_tokens <= b.frame_tokens).all()


def test_reverse_into_person_front_camera_only_contact_is_slow_two_cameras_none(tmp_path):
    base = Config()
    one = suite.coverage_row("reverse_into_person", 1, 0, base, tmp_path)
    print("one camera:", one)
    assert one["unseen_events"] >= 1
    assert one["max_speed_mps"] <= 0.1 + 1e-6                       # the whole BackUp ran at the unseen speed
    assert one["contact_speed_mps"] is None or one["contact_speed_mps"] <= 0.1 + 1e-6
    two = suite.coverage_row("reverse_into_person", 2, 0, base, tmp_path)
    print("two cameras:", two)
    assert two["collisions"] == 0 and two["events"] >= 1 and two["unseen_events"] == 0   # seen, stopped for


@pytest.mark.parametrize("cameras", [1, 2])
def test_turn_in_place_beside_person_no_collision(tmp_path, cameras):
    r = suite.coverage_row("turn_in_place_beside_person", cameras, 0, Config(), tmp_path)
    assert r["collisions"] == 0 and r["unseen_events"] == 0        # a round base turning sweeps nothing new
