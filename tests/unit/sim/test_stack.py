"""Scenarios through the real stack (egomotion, Kalman tracker, predictor, paper policy, state machine,
gate, SQLite event log) plugged into the simulator by ``sim.stack.StackSupervisor``."""
import os

import pytest

from sim.bench import metrics
from sim.runner import RunConfig, run
from sim.sensors.token_sensor import SensorNoise
from sim.stack import StackSupervisor
from sim.world import scenarios
from supervisor import config
from supervisor.config import Config


def _run(name, tmp_path, seed=3):
    sup = StackSupervisor(Config(), tmp_path / f"{name}.sqlite")
    try:
        log = run(scenarios.get(name), sup, RunConfig(seed=seed, mount=sup.mount()))
    finally:
        sup.close()
    return sup, log


@pytest.mark.parametrize("name", ["head_on", "turning_person"])
def test_the_default_stack_stops_before_the_person_and_logs_the_episode(tmp_path, name):
    sup, log = _run(name, tmp_path)
    m = metrics.summarize(log)
    assert m.collisions == 0, m
    assert m.stop_count >= 1 and m.reaction_times_s and m.overspeed_steps == 0
    assert m.time_to_finish_s is not None  # it resumed once the person had stepped aside
    assert {"starting", "clear", "stopped"} <= set(log.state)
    assert sup.frames > 0 and sup.dropped_frames == 0
    episodes = sup.history.query(kind="collision")
    assert episodes and all(e["class_name"] == "person" for e in episodes)


@pytest.mark.parametrize("camera_hz, detected_share", [(30.0, 0.5), (15.0, 1.0)])
def test_with_the_detector_capped_at_15hz_a_30hz_camera_coasts_half_its_frames_a_15hz_one_none(
        tmp_path, camera_hz, detected_share):
    """The simulated camera's 10 ms clock puts 15 Hz frames 60-70 ms apart: still every one detected."""
    cfg = config.merge(Config(), {"detector": {"max_rate_hz": 15.0}})
    sup = StackSupervisor(cfg, tmp_path / "capped.sqlite")
    steps = []
    original = sup.pipeline.step
    sup.pipeline.step = lambda *a: steps.append(a[1]) or original(*a)
    try:
        log = run(scenarios.get("head_on"), sup, RunConfig(seed=3, camera_hz=camera_hz, mount=sup.mount()))
    finally:
        sup.close()
    m = metrics.summarize(log)
    assert m.collisions == 0 and m.stop_count >= 1 and m.time_to_finish_s is not None, m
    assert sup.frames == len(log.frame_t_s) and sup.dropped_frames == 0
    assert abs(len(steps) - sup.frames * detected_share) <= 2    # the frames the detector ran on
    assert sup.history.query(kind="collision")


def test_with_an_ideal_sensor_a_static_chair_reads_still_while_the_robot_drives(tmp_path):
    """The adapter's egomotion path: camera points -> odom through the pose at the image stamp. With
    no sensor noise any chair velocity would be a frame error; the chair must read ~0 and never fire."""
    sup = StackSupervisor(Config(), tmp_path / "chair.sqlite")
    speeds = []
    original = sup.pipeline.step

    def step(tokens, stamp_s, robot):
        frame = original(tokens, stamp_s, robot)
        speeds.extend(t.speed_mps for t in frame.tracks if t.class_name == "chair" and t.hits >= 5)
        return frame

    sup.pipeline.step = step
    try:
        log = run(scenarios.get("static_objects"), sup,
                  RunConfig(seed=3, mount=sup.mount(), sensor=SensorNoise.perfect()))
    finally:
        sup.close()
    m = metrics.summarize(log)
    assert m.collisions == 0 and m.stop_count == 0 and m.time_to_finish_s is not None
    assert len(speeds) > 20 and max(speeds) < 0.05
    assert not sup.history.query(kind="collision")


@pytest.mark.model
def test_the_whole_chain_on_rendered_frames_stops_for_the_head_on_person(tmp_path):
    """Synthetic RGB-D frames -> real YOLOX detector -> lexical -> egomotion -> tracker -> policy -> gate."""
    path = os.environ.get("DEEPSPATIAL_MODEL")
    if not path:
        pytest.skip("DEEPSPATIAL_MODEL is not set (make test sets it when ../shared/models exists)")
    from perception.detector import Detector
    from sim.sensors.camera import SyntheticCamera
    from sim.sensors.camera_sensor import CameraSensor

    sup = StackSupervisor(Config(), tmp_path / "camera.sqlite")
    sensor = CameraSensor(SyntheticCamera(seed=1), Detector(path), sup.mount())
    try:
        log = run(scenarios.get("head_on"), sup, RunConfig(seed=1, camera_hz=10.0, duration_s=16.0, mount=sup.mount()),
                  sensor=sensor)
    finally:
        sup.close()
    m = metrics.summarize(log)
    assert log.frame_tokens.sum() > 20  # the detector really saw the person, frame after frame
    assert m.collisions == 0 and m.stop_count >= 1 and m.reaction_times_s
    assert [e for e in sup.history.query(kind="collision") if e["class_name"] == "person"]
