"""SPEC 9.1 evaluation: sample counting, known answers on synthetic files, and the real UCY acceptance."""
import json
import os
from pathlib import Path

import numpy as np
import pytest

from perception.evaluation import evaluate, evaluate_file, load_trajectories
from perception.types import Box, Token
from deepspatial.cli import main

UCY = os.environ.get("DEEPSPATIAL_UCY_DIR")


def write(path: Path, rows) -> Path:
    path.write_text("".join(f"{f:g}\t{p:g}\t{x:.6f}\t{y:.6f}\n" for f, p, x, y in rows))
    return path


def straight(ped, n, x0, y0, vx, vy, frame0=0):
    """n annotations every 10 frames (0.4 s at 25 fps) on a straight line."""
    return [(frame0 + 10 * k, ped, x0 + vx * 0.4 * k, y0 + vy * 0.4 * k) for k in range(n)]


@pytest.fixture
def lines(tmp_path):
    rows = straight(1, 30, 0.0, 0.0, 1.0, 0.0) + straight(2, 10, 0.0, 5.0, 0.5, 0.0) \
        + straight(3, 21, 10.0, -5.0, 0.0, 1.2, frame0=40)
    return write(tmp_path / "lines.txt", sorted(rows))


def test_samples_are_counted_as_the_spec_defines(lines):
    # ped 1: 30 annotations over 11.6 s; k >= 7 (8 annotations) and t_k + 5 <= 11.6 -> k in 7..16: 10
    # ped 2: last annotation at 3.6 s: none.  ped 3: 21 annotations, 8.0 s: k in 7..7+ (8.0-5)/0.4 -> 7..7: 1
    r = evaluate_file(lines, 25.0, method="cv")
    assert r["samples"] == 10 + 0 + 1
    # history 12: ped 1 k in 11..16 (6), ped 3 none
    assert evaluate_file(lines, 25.0, method="cv", history=12)["samples"] == 6
    # max horizon 1 s: ped 1 k in 7..26 (20), ped 2 none (t_k <= 2.6 s needs k <= 6), ped 3 k in 7..17 (11)
    assert evaluate_file(lines, 25.0, method="cv", horizons=[1.0])["samples"] == 20 + 11


def test_cv_is_exact_on_straight_lines_and_every_method_sees_the_same_samples(lines):
    results = {m: evaluate_file(lines, 25.0, method=m) for m in ("cv", "ca", "paper", "default", "kalman_cv")}
    assert {r["samples"] for r in results.values()} == {11}
    for m in ("cv", "ca"):
        for h in ("1", "3", "5"):
            assert results[m]["horizons"][h]["mean_m"] == pytest.approx(0.0, abs=1e-9)
    # the Kalman filter has converged after 8 annotations of a straight line: cv from it is close
    assert results["kalman_cv"]["horizons"]["5"]["mean_m"] < 0.05
    assert set(results["default"]) >= {"method", "association", "samples", "horizons"}
    assert "missed" not in results["default"]                 # oracle: no misses, no switches


def test_known_cv_and_ca_error_on_a_parabola(tmp_path):
    # x = t^2: cv from the last two annotations errs by h^2 + 0.4 h, ca by 0.4 h (velocity at t - 0.2 s)
    rows = [(10 * k, 1, (0.4 * k) ** 2, 0.0) for k in range(20)]
    f = write(tmp_path / "parabola.txt", rows)
    h = 1.2
    cv = evaluate_file(f, 25.0, method="cv", horizons=[h])["horizons"]["1.2"]
    ca = evaluate_file(f, 25.0, method="ca", horizons=[h])["horizons"]["1.2"]
    assert cv["mean_m"] == pytest.approx(h * h + 0.4 * h, abs=1e-6)
    assert cv["median_m"] == pytest.approx(h * h + 0.4 * h, abs=1e-6)
    assert ca["mean_m"] == pytest.approx(0.4 * h, abs=1e-6)


def test_tracker_association_on_separated_walkers_has_no_misses_or_switches(lines):
    oracle = evaluate_file(lines, 25.0, method="default")
    tracked = evaluate_file(lines, 25.0, method="default", association="tracker")
    assert tracked["samples"] == oracle["samples"]
    assert tracked["missed"] == 0 and tracked["id_switches"] == 0
    assert tracked["horizons"]["3"]["mean_m"] == pytest.approx(oracle["horizons"]["3"]["mean_m"], rel=1e-6)


def test_crossing_walkers_are_scored_by_the_track_their_token_took(tmp_path):
    # two walkers cross head-on 0.2 m apart: whatever the tracker does, each sample is scored or missed
    rows = sorted(straight(1, 30, 0.0, 0.0, 1.0, 0.0) + straight(2, 30, 11.6, 0.2, -1.0, 0.0))
    r = evaluate_file(write(tmp_path / "cross.txt", rows), 25.0, method="default", association="tracker")
    assert r["samples"] == 20 and r["scored"] + r["missed"] == 20
    assert r["id_switches"] >= 0


def test_bad_inputs_are_clear_errors(lines, tmp_path):
    with pytest.raises(ValueError, match="unknown method"):
        evaluate_file(lines, 25.0, method="magic")
    with pytest.raises(ValueError, match="association must be 'oracle'"):
        evaluate_file(lines, 25.0, method="cv", association="tracker")
    with pytest.raises(ValueError, match="frame_rate"):
        evaluate_file(lines, 0.0)
    with pytest.raises(ValueError, match="horizons"):
        evaluate_file(lines, 25.0, horizons=[-1.0])
    bad = tmp_path / "bad.txt"
    bad.write_text("0 1 2.0\n")
    with pytest.raises(ValueError, match="bad.txt:1: expected 4 columns"):
        load_trajectories(bad)
    with pytest.raises(FileNotFoundError):
        load_trajectories(tmp_path / "missing.txt")


def test_cli_prints_a_table_beside_the_baseline_or_json(lines, capsys):
    assert main(["eval-trajectories", str(lines), "--frame-rate", "25", "--method", "cv", "--format", "json"]) == 0
    (out,) = json.loads(capsys.readouterr().out)  # cv is its own baseline
    assert out["method"] == "cv" and out["association"] == "oracle" and out["samples"] == 11
    assert main(["eval-trajectories", str(lines), "--frame-rate", "25", "--method", "paper"]) == 0
    table = capsys.readouterr().out.splitlines()
    assert table[1].split()[:2] == ["method", "scored"]
    assert [row.split()[0] for row in table[2:4]] == ["cv", "paper"]


def test_cli_warns_when_the_frame_rate_makes_walking_implausible():
    """zara01's frames are numbered at 25 fps: read at 2.5 Hz its people crawl at a tenth of their speed."""
    import subprocess
    import sys

    path = Path(UCY or "/nonexistent") / "crowds_zara01.txt"
    if not path.is_file():
        pytest.skip(f"{path} missing: DEEPSPATIAL_UCY_DIR names the UCY files")
    done = subprocess.run([sys.executable, "-m", "deepspatial.cli", "eval-trajectories", str(path), "--frame-rate",
                           "2.5", "--method", "cv"], capture_output=True, text=True, timeout=120,
                          env={**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parent.parent)})
    assert done.returncode == 0 and "--frame-rate 2.5 on 25 fps numbering" in done.stderr, done.stderr


FILES = ["crowds_zara01.txt", "crowds_zara02.txt", "crowds_zara03.txt", "students001.txt", "students003.txt",
         "uni_examples.txt"]


@pytest.mark.skipif(not UCY, reason="DEEPSPATIAL_UCY_DIR not set (the UCY development data)")
def test_acceptance_on_real_pedestrians():
    """The issue's targets on the six UCY files (Edinburgh and the left-out figures: make eval): the default never
    worse than cv at any horizon (where it is cv, equal up to float rounding), its 2-sigma circle holding 80-92 % of the truth; tracker association on zara01
    within 5 % of its oracle."""
    for f in FILES:
        cv = evaluate_file(Path(UCY) / f, 25.0, method="cv")["horizons"]
        r = evaluate_file(Path(UCY) / f, 25.0, method="default")
        for h in ("1", "3", "5"):
            assert r["horizons"][h]["mean_m"] <= cv[h]["mean_m"] * (1 + 1e-9), (f, h)   # equal up to rounding
            assert 0.80 <= r["uncertainty"][h]["within_2sigma"] <= 0.92, (f, h, r["uncertainty"])
    zara01 = Path(UCY) / "crowds_zara01.txt"
    oracle = evaluate_file(zara01, 25.0, method="default")["horizons"]
    tracked = evaluate_file(zara01, 25.0, method="default", association="tracker")
    for h in ("1", "3", "5"):
        assert tracked["horizons"][h]["mean_m"] <= 1.05 * oracle[h]["mean_m"], h
    assert tracked["missed"] < 0.05 * tracked["samples"]


# ---- moving observer (SPEC 9.1 --odometry) ---------------------------------------------------------------

def drive_and_turn(frames, frame_rate):
    """base_link pose in odom at each frame: 0.6 m/s forward, turning at w(t) = sin(0.7 t) rad/s (|w| <= 1)."""
    f = np.arange(frames.min(), frames.max() + 1)
    t = f / frame_rate
    w = np.sin(0.7 * t)
    yaw = np.concatenate([[0.3], 0.3 + np.cumsum(0.5 * (w[1:] + w[:-1]) * np.diff(t))])
    x = np.concatenate([[-2.0], -2.0 + np.cumsum(0.6 * np.cos(yaw[:-1]) * np.diff(t))])
    y = np.concatenate([[1.0], 1.0 + np.cumsum(0.6 * np.sin(yaw[:-1]) * np.diff(t))])
    assert np.max(np.abs(w)) <= 1.0
    return np.column_stack([f, x, y, yaw])


def seen_from(data, odom):
    """The odom rows ``data`` as the robot at ``odom`` sees them: x, y in its base_link."""
    pose = {row[0]: row[1:] for row in odom}
    out = data.copy()
    for n, (f, _, x, y) in enumerate(data):
        px, py, yaw = pose[f]
        c, s = np.cos(yaw), np.sin(yaw)
        dx, dy = x - px, y - py
        out[n, 2], out[n, 3] = c * dx + s * dy, -s * dx + c * dy          # R(yaw)^T (p - t)
    return out


def write_odom(path, odom):
    path.write_text("".join(f"{f:g}\t{x:.17g}\t{y:.17g}\t{yaw:.17g}\n" for f, x, y, yaw in odom))
    return path


def write_exact(path, rows):
    path.write_text("".join(f"{f:g}\t{p:g}\t{x:.17g}\t{y:.17g}\n" for f, p, x, y in rows))
    return path


def _same_figures(a, b):
    assert a["samples"] == b["samples"] and a.get("missed") == b.get("missed")
    assert a.get("id_switches") == b.get("id_switches")
    for h in a["horizons"]:
        for k in ("mean_m", "median_m"):
            assert b["horizons"][h][k] == pytest.approx(a["horizons"][h][k], rel=1e-7, abs=1e-9), (h, k)


def _moving_observer_case(data, tmp_path, frame_rate, methods):
    odom = drive_and_turn(data[:, 0], frame_rate)
    in_odom = write_exact(tmp_path / "odom_frame.txt", data)
    seen = write_exact(tmp_path / "base_link.txt", seen_from(data, odom))
    odom_file = write_odom(tmp_path / "robot.txt", odom)
    for method, association in methods:
        direct = evaluate_file(in_odom, frame_rate, method=method, association=association)
        moving = evaluate_file(seen, frame_rate, method=method, association=association, odometry=odom_file)
        _same_figures(direct, moving)
        assert moving["odometry"] == "robot.txt"
    # the test can fail: the same base_link file read as if it were odom gives other figures
    naive = evaluate_file(seen, frame_rate, method="default")
    direct = evaluate_file(in_odom, frame_rate, method="default")
    assert naive["horizons"]["3"]["mean_m"] > 1.5 * direct["horizons"]["3"]["mean_m"]


def test_moving_observer_equals_the_same_people_in_odom(lines, tmp_path):
    _moving_observer_case(load_trajectories(lines), tmp_path, 25.0,
                          [("default", "oracle"), ("cv", "oracle"), ("paper", "oracle"), ("default", "tracker")])


@pytest.mark.skipif(not UCY, reason="DEEPSPATIAL_UCY_DIR not set (the UCY development data)")
@pytest.mark.parametrize("fname", ["crowds_zara01.txt", "uni_examples.txt"])
def test_moving_observer_on_ucy_scenes_equals_odom(fname, tmp_path):
    data = load_trajectories(Path(UCY) / fname)
    _moving_observer_case(data, tmp_path, 25.0, [("default", "oracle"), ("cv", "oracle"), ("default", "tracker")])


def test_still_object_seen_from_a_robot_turning_in_place_reads_still(tmp_path):
    # 50 Hz odometry, 10 Hz observations of a person standing at (3, 1) in odom; the robot spins at 1 rad/s
    # about its own centre. In base_link the person circles at 3.2 m/s; in odom it must read < 0.05 m/s.
    from perception.evaluation import observed_to_odom
    from perception.pipeline import PipelineParams
    from perception.tracking import KalmanParams, KalmanTracker
    frame_rate = 50.0
    f = np.arange(0, 500)
    odom = np.column_stack([f, np.zeros(f.size), np.zeros(f.size), f / frame_rate * 1.0])
    data = np.array([[k, 1.0, 3.0, 1.0] for k in range(0, 500, 5)])
    seen = seen_from(data, odom)
    back = observed_to_odom(seen, odom, frame_rate)
    assert np.allclose(back[:, 2:4], data[:, 2:4], atol=1e-9)
    params = PipelineParams()
    for label, rows in (("through egomotion", back), ("base_link as if odom", seen)):
        tracker = params.make_tracker()
        speeds = []
        for fr, _, x, y in rows:
            t = fr / frame_rate
            (tr,) = tracker.update([Token(class_name="person", score=1.0, box=Box(0, 0, 0, 0), stamp_s=t,
                                          position=(x, y, 0.0))], t)
            speeds.append(np.hypot(*tr.filter_velocity) if tr.filter_velocity is not None else tr.speed_mps)
        if label == "through egomotion":
            assert max(speeds[10:]) < 0.05, label
        else:
            assert np.median(speeds[10:]) > 1.0, label                   # the test can fail


def test_odometry_bad_inputs_are_clear_errors(lines, tmp_path, capsys):
    data = load_trajectories(lines)
    odom = drive_and_turn(data[:, 0], 25.0)
    late = write_odom(tmp_path / "late.txt", odom[odom[:, 0] >= 40])          # starts after the first frame
    with pytest.raises(ValueError, match="frame 0: no odometry pose"):
        evaluate_file(lines, 25.0, odometry=late)
    dup = write_odom(tmp_path / "dup.txt", np.vstack([odom, odom[:1]]))
    with pytest.raises(ValueError, match="two odometry rows for the same frame"):
        evaluate_file(lines, 25.0, odometry=dup)
    (tmp_path / "short.txt").write_text("0 1 2\n")
    with pytest.raises(ValueError, match="'frame x y yaw'"):
        evaluate_file(lines, 25.0, odometry=tmp_path / "short.txt")
    good = write_odom(tmp_path / "good.txt", odom)
    assert main(["eval-trajectories", str(lines), "--frame-rate", "25", "--odometry", str(good),
                 "--format", "json"]) == 0
    assert json.loads(capsys.readouterr().out)[-1]["odometry"] == "good.txt"
    assert main(["eval-trajectories", str(lines), "--frame-rate", "25", "--odometry", str(late)]) == 2
