"""Coverage: the ground a command sweeps must have been seen lately; else slow, stop or allow (supervisor/coverage.py)."""
import math

import pytest

from perception.types import CameraView, OdomSample, RobotState
from supervisor.build import build_service
from supervisor.config import Config, ConfigRefused, CoverageConfig, RobotConfig, merge
from supervisor.coverage import Coverage, swept_points, Footprint, view_from_mount
from supervisor.gate import ZERO, Command
from testbed.decision_fakes import robot

HERE = RobotState(0.0, 0.0, 0.0)
RECT = [(0.35, 0.25), (-0.35, 0.25), (-0.35, -0.25), (0.35, -0.25)]


def front(stamp=0.0, pose=HERE, half_fov=math.radians(43.5)):
    return view_from_mount(Config().camera_sources()[0], pose, stamp, half_fov)


def rear(stamp=0.0, pose=HERE):
    return CameraView("rear", stamp, pose.x, pose.y, pose.yaw + math.pi, math.radians(43.5), 6.0)


def cover(*views, robot_cfg=RobotConfig(), **params):
    c = Coverage(CoverageConfig(**params), robot_cfg)
    for v in views:
        assert c.record(v)
    return c


def fastest(c, cmd):
    return c.footprint.fastest_mps(cmd.linear_x, cmd.linear_y, cmd.angular_z)


def test_forward_with_a_front_camera_from_a_standstill_passes():
    c = cover(front())
    for cmd in (Command(0.2), Command(1.0), Command(0.5, angular_z=0.3)):
        v = c.check(cmd, HERE, 0.05)
        assert not v.unseen and v.out == cmd and v.swept_points > 10


def test_a_forward_arc_counts_the_ground_a_turning_camera_will_see_lead_s_ahead():
    bend = Command(0.5, angular_z=0.8)                        # a corner of the bench's corridor
    assert not cover(front()).check(bend, HERE, 0.05).unseen
    strict = cover(front(), lead_s=1.0).check(bend, HERE, 0.05)   # no credit: the ground round the bend is unseen
    assert strict.unseen and strict.direction in ("left", "ahead")
    assert cover(front()).check(Command(-0.3, angular_z=0.8), HERE, 0.05).unseen   # backwards: never


def test_reverse_with_a_front_camera_only_is_slowed_to_the_unseen_speed():
    c = cover(front())
    v = c.check(Command(-0.15), HERE, 0.05)
    assert v.unseen and v.direction == "behind"
    assert v.out.linear_x == pytest.approx(-0.1) and fastest(c, v.out) <= 0.1 + 1e-9
    v = c.check(Command(-0.3, angular_z=0.4), HERE, 0.05)   # both scaled by one factor: the arc is kept
    assert v.unseen and fastest(c, v.out) == pytest.approx(0.1)
    assert v.out.angular_z / v.out.linear_x == pytest.approx(0.4 / -0.3)
    slow = c.check(Command(-0.05), HERE, 0.05)               # already slower: sent as asked, still unseen
    assert slow.unseen and slow.out == Command(-0.05)


def test_a_rear_view_lets_the_reverse_pass():
    c = cover(front(), rear())
    v = c.check(Command(-0.15), HERE, 0.05)
    assert not v.unseen and v.out == Command(-0.15)


@pytest.mark.parametrize("mode, expect", [("stop", ZERO), ("allow", Command(-0.15))])
def test_stop_and_allow(mode, expect):
    v = cover(front(), unseen=mode).check(Command(-0.15), HERE, 0.05)
    assert v.unseen and v.out == expect


def test_stale_views_expire():
    c = cover(front(0.0), rear(0.0), max_age_s=1.0)
    assert not c.check(Command(-0.15), HERE, 0.9).unseen
    late = c.check(Command(-0.15), HERE, 1.2)                 # the rear camera's view is 1.2 s old
    assert late.unseen and late.out.linear_x == pytest.approx(-0.1)
    assert c.check(Command(0.3), HERE, 1.2).unseen            # and the front's too: nothing seen lately
    assert c.ages(1.2) == {"front": pytest.approx(1.2), "rear": pytest.approx(1.2)}


def test_views_are_odom_frame_the_robot_turned_around_since():
    # the robot now faces back (yaw pi): its front camera's view looks along -x of odom, and the ground behind it
    # is +x, where nothing looked
    pose = RobotState(0.0, 0.0, math.pi)
    c = cover(front(0.0, pose))
    assert not c.check(Command(0.5), pose, 0.05).unseen
    assert c.check(Command(-0.2), pose, 0.05).unseen
    assert c.check(Command(0.5), HERE, 0.05).unseen            # the same view, the robot facing the other way


def test_turning_in_place_a_circle_sweeps_nothing_a_polygon_its_corners():
    spin = Command(angular_z=1.0)
    circle = cover(front())
    assert not len(swept_points(circle.footprint, 0.0, 0.0, 1.0, 1.0))
    assert not circle.check(spin, HERE, 0.05).unseen
    box = cover(front(), robot_cfg=RobotConfig(polygon=RECT))
    v = box.check(spin, HERE, 0.05)
    assert v.unseen and v.direction in ("behind", "left", "right")
    assert fastest(box, v.out) == pytest.approx(0.1) and v.out.linear_x == 0.0
    box4 = cover(front(), rear(), robot_cfg=RobotConfig(polygon=RECT))
    assert not box4.check(spin, HERE, 0.05).unseen           # both ends watched: the corners sweep seen ground


def test_the_polygon_footprint_drives_forward_and_its_fastest_point_is_a_corner():
    fp = Footprint(RobotConfig(polygon=RECT))
    assert fp.fastest_mps(0.0, 0.0, 1.0) == pytest.approx(math.hypot(0.35, 0.25))
    assert not cover(front(), robot_cfg=RobotConfig(polygon=RECT)).check(Command(0.5), HERE, 0.05).unseen


def test_no_pose_means_every_swept_point_is_unseen_and_a_non_finite_command_is_zero():
    c = cover(front(), rear())
    assert c.check(Command(0.3), None, 0.05).unseen
    v = c.check(Command(math.nan), HERE, 0.05)
    assert v.unseen and v.out == ZERO
    assert not c.check(ZERO, HERE, 0.05).unseen               # standing still sweeps nothing


@pytest.mark.parametrize("bad", [dict(x=math.nan), dict(yaw=math.inf), dict(half_fov_rad=0.0), dict(half_fov_rad=4.0),
                                 dict(range_m=-1.0), dict(range_m=1e9), dict(stamp_s=math.nan), dict(camera=""),
                                 dict(x="1.0"), dict(range_m=True)])
def test_garbage_views_are_refused_and_counted(bad):
    c = cover()
    fields = dict(camera="rear", stamp_s=0.0, x=0.0, y=0.0, yaw=math.pi, half_fov_rad=0.7, range_m=6.0)
    assert not c.record(CameraView(**{**fields, **bad}))
    assert c.refused_views == 1 and c.ages(0.0) == {}
    assert c.check(Command(-0.15), HERE, 0.05).unseen         # it did not count as seeing anything


def test_an_older_view_of_a_camera_is_refused():
    c = cover(front(1.0))
    assert not c.record(front(0.5)) and c.refused_views == 1


def test_weakening_coverage_is_refused_live(tmp_path):
    svc = build_service(merge(Config(), {"events": {"path": str(tmp_path / "ev.sqlite")}}), clock=lambda: 0.0)
    svc.start()
    try:
        for patch in ({"unseen": "allow"}, {"unseen_speed_mps": 0.3}, {"max_age_s": 2.0}, {"near_m": 0.5},
                      {"horizon_s": 0.5}):
            with pytest.raises(ConfigRefused, match="coverage.*weakens supervision"):
                svc.apply_config({"coverage": patch})
        svc.apply_config({"coverage": {"unseen": "stop", "unseen_speed_mps": 0.05}})
        assert svc._coverage.params.unseen == "stop"
        with pytest.raises(ConfigRefused, match="coverage.unseen"):
            svc.apply_config({"coverage": {"unseen": "slow"}})
        with pytest.raises(ConfigRefused, match="robot.radius_m.*restart"):
            svc.apply_config({"robot": {"radius_m": 0.2}})
    finally:
        svc.close()


class _Clock:
    t = 100.0

    def __call__(self):
        return self.t


def _drive(svc, clock, cmd, seconds, view=None):
    outs = []
    for _ in range(int(round(seconds / 0.05))):
        clock.t = round(clock.t + 0.05, 6)
        now = clock.t
        svc.on_odom(OdomSample(now, 0.0, 0.0, 0.0, 0.0, 0.0))
        if round(now * 20) % 2 == 0:
            svc.on_frame([], [], robot(v=0.0, stamp=now), now, view=view(now) if view else None)
        outs.append(svc.on_command(cmd, now))
    return outs


def test_the_service_limits_a_reverse_once_per_run_and_status_shows_it(tmp_path):
    clock = _Clock()
    svc = build_service(merge(Config(), {"events": {"path": str(tmp_path / "ev.sqlite")}}), clock=clock)
    svc.start()
    try:
        fwd = _drive(svc, clock, Command(0.3), 1.5)               # view-less frames: the one camera's mount
        assert fwd[-1] == Command(0.3) and svc.status().coverage["cameras"]["front"]["fresh"]
        back = _drive(svc, clock, Command(-0.3, angular_z=0.2), 1.0)
        assert all(o.linear_x == pytest.approx(-0.3 * 0.1 / (0.3 + 0.2 * 0.3)) for o in back)
        st = svc.status().coverage
        assert st["limiting"] and st["mode"] == "slow" and st["unseen_commands"] == 20
        _drive(svc, clock, Command(0.3), 0.5)                     # the run ends...
        assert not svc.status().coverage["limiting"]
        _drive(svc, clock, Command(-0.3), 0.5)                    # ...and a new one is a second event
        assert svc.events.flush()
        rows = svc.history.query(kind="unseen_ground", limit=100)
        assert len(rows) == 2
        first = min(rows, key=lambda r: r["id"])
        assert first["detail"]["direction"] == "behind" and first["detail"]["mode"] == "slow"
        assert first["detail"]["in"]["linear_x"] == -0.3 and first["detail"]["out"]["linear_x"] > -0.3
        # a rear view too: the reverse passes
        rear_view = lambda now: rear(now)
        out = _drive(svc, clock, Command(-0.3), 0.5, view=rear_view)
        assert out[-1] == Command(-0.3)
    finally:
        svc.close()
