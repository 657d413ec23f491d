"""A live config change (what PATCH /api/v1/config or a parameter set does) reaches the perception forecaster
atomically, held by the supervisor service or by a LiveConfig where perception runs alone; a restart-only or
weakening one is refused on both and changes nothing."""
import pytest

from perception.types import Box, RobotState, Token
from supervisor.build import build_service
from supervisor.config import Config, ConfigError, ConfigRefused, merge
from supervisor.live_config import LiveConfig
from supervisor.perception_factory import build_pipeline, follow_config


def _walker_frames(pipeline, t0=0.0, n=12):
    """A person walking at the static robot at 1 m/s from 4 m, 10 Hz; returns the last frame."""
    frame = None
    for k in range(n):
        t = t0 + 0.1 * k
        tok = Token("person", 0.9, Box(320, 240, 80, 200), t, (0.0, 0.0, 4.0 - t), (4.0 - t, 0.0, 0.0), 120, 1.0, 50)
        frame = pipeline.step([tok], t, RobotState(0.0, 0.0, 0.0, stamp_s=t))
    return frame


@pytest.fixture(params=["service", "perception alone"])
def rig(tmp_path, request):
    cfg = merge(Config(), {"events": {"path": str(tmp_path / "ev.sqlite")}})
    svc = build_service(cfg) if request.param == "service" else LiveConfig(cfg)
    if request.param == "service":
        svc.start()
    pipeline = build_pipeline(svc.config())
    follow_config(svc, pipeline)
    yield svc, pipeline
    if request.param == "service":
        svc.close()


def test_collision_thresholds_follow_a_patch(rig):
    svc, pipeline = rig
    before = _walker_frames(pipeline)
    assert before.forecasts[0].threshold_m == Config().collision.alive_threshold_m   # a person: alive
    svc.apply_config({"collision": {"alive_threshold_m": 0.9, "threshold_m": 0.6}})
    after = _walker_frames(pipeline, t0=1.2, n=3)
    assert after.forecasts[0].threshold_m == 0.9
    assert after.tracks[0].id == before.tracks[0].id  # the tracker kept its track


@pytest.mark.parametrize("patch, says", [({"prediction": {"horizons_s": [2, 4]}}, "restart"),
                                         ({"collision": {"alive_threshold_m": 0.3}}, "weakens supervision")])
def test_a_restart_only_or_weakening_change_is_refused_on_both_holders(rig, patch, says):
    svc, pipeline = rig
    forecaster = pipeline.forecaster
    with pytest.raises(ConfigRefused, match=says):
        svc.apply_config(patch)
    assert pipeline.forecaster is forecaster and svc.config() == merge(Config(), {"events": svc.config().events.model_dump()})


def test_a_rejected_change_changes_neither_side(rig):
    svc, pipeline = rig
    forecaster = pipeline.forecaster
    with pytest.raises(ConfigError, match="prediction.horizons_s"):
        svc.apply_config({"prediction": {"horizons_s": [-1]}})
    assert pipeline.forecaster is forecaster and svc.config().prediction.horizons_s == [1.0, 3.0, 5.0]


def test_a_failing_prepare_rejects_the_whole_change(rig):
    svc, pipeline = rig

    def refuse(new):
        raise ValueError("not today")

    svc.add_config_listener(refuse)
    forecaster = pipeline.forecaster
    with pytest.raises(ConfigError, match="not today"):
        svc.apply_config({"collision": {"threshold_m": 0.8}})
    assert pipeline.forecaster is forecaster and svc.config().collision.threshold_m == Config().collision.threshold_m


def test_an_unrelated_change_keeps_the_forecaster(rig):
    svc, pipeline = rig
    forecaster = pipeline.forecaster
    svc.apply_config({"supervisor": {"resume_hold_s": 2.0}})
    assert pipeline.forecaster is forecaster
