"""The live-config contract (issue 24 point 3, issue 28 point 1): every setting of the config model is applied
live or refused while running, per its metadata in supervisor/config.py; a weakening change, or one below a
retention floor, is refused with a reason; the README's table is the one the model prints."""
import re
from pathlib import Path

import pytest

from supervisor.config import (LIVENESS, Config, ConfigError, ConfigRefused, liveness, liveness_table, merge,
                               setting_keys, validate)
from supervisor.build import build_service

README = Path(__file__).resolve().parents[3] / "README.md"


@pytest.fixture
def svc(tmp_path):
    s = build_service(merge(Config(), {"events": {"path": str(tmp_path / "ev.sqlite")}}))
    s.start()
    yield s
    s.close()


def test_every_key_of_the_model_is_live_or_restart():
    keys = list(setting_keys())
    assert len(keys) > 100 and "supervisor.odom_timeout_s" in keys and "policy.ttc.min_scale" in keys
    for key in keys:
        meta = liveness(key)                       # KeyError: a setting nobody classified
        assert meta.live in (True, False), key
        if meta.live:                              # a live setting says which way is safe, one by one
            assert key in LIVENESS and (meta.safer in ("lower", "higher") or meta.weakening or meta.order), key
    sections = set(Config.model_fields)
    for entry in LIVENESS:                         # no metadata for a key that does not exist
        assert entry in sections or entry in keys, entry


@pytest.mark.parametrize("patch, key", [({"policy": {"kind": "none"}}, "policy.kind"),
                                        ({"supervisor": {"odom_timeout_s": 60}}, "supervisor.odom_timeout_s"),
                                        ({"policy": {"paper": {"closest_approach": False}}},
                                         "policy.paper.closest_approach"),
                                        ({"collision": {"threshold_m": 0.2}}, "collision.threshold_m"),
                                        ({"events": {"retention_days": 2}}, "events.retention_days")])
def test_a_weakening_change_is_refused_with_a_reason_under_the_default_config(svc, patch, key):
    before = svc.config()
    with pytest.raises(ConfigRefused, match=re.escape(key) + ".*weakens supervision: needs a restart with the new"):
        svc.apply_config(patch)
    assert svc.config() is before and not svc.history.query(kind="config")


def test_a_restart_only_change_is_refused_naming_every_key(svc):
    with pytest.raises(ConfigRefused) as err:
        svc.apply_config({"camera": {"translation_m": [0.1, 0.0, 0.5]}, "tracker": {"kind": "paper"},
                          "ros": {"live_parameters": True}})
    assert set(err.value.keys) == {"camera.translation_m", "tracker.kind", "ros.live_parameters"}
    assert "restart" in str(err.value)


@pytest.mark.parametrize("patch, key", [({"events": {"retention_days": 0.5}}, "events.retention_days"),
                                        ({"events": {"max_size_mb": 8}}, "events.max_size_mb"),
                                        ({"recording": {"quota_mb": 1}}, "recording.quota_mb")])
def test_retention_and_quotas_have_floors(svc, patch, key):
    with pytest.raises(ConfigError, match=re.escape(key) + ": Input should be greater than or equal to"):
        svc.apply_config(patch)
    with pytest.raises(ConfigError, match=re.escape(key)):
        validate(patch)                            # at start too, not only while running


def test_each_live_group_takes_effect_in_the_running_service(svc):
    """Tightening is accepted and reaches the part that uses it: machine, policy, event log, recorder."""
    svc.apply_config({"supervisor": {"odom_timeout_s": 0.3, "resume_hold_s": 2.0, "latch_faults": True},
                      "policy": {"kind": "ttc", "ttc": {"stop_ttc_s": 1.5}},
                      "collision": {"threshold_m": 0.6},
                      "events": {"retention_days": 60, "max_size_mb": 1024},
                      "recording": {"quota_mb": 2048, "frame_hz": 4.0}}, "test")
    machine = svc._machine.config
    assert (machine.odom_timeout_s, machine.resume_hold_s, machine.latch_faults) == (0.3, 2.0, True)
    assert svc.status().policy == "ttc" and svc._policy.stop_ttc_s == 1.5 and svc._policy.threshold_m == 0.6
    assert (svc.events.retention_days, svc.events.max_size_mb) == (60, 1024)
    assert (svc.recorder.cfg.quota_mb, svc.recorder.cfg.frame_hz) == (2048, 4.0)
    [event] = svc.history.query(kind="config")
    assert event["reason"].startswith("config changed by test: ")
    # and back to the start value is weakening now: only a restart loosens
    with pytest.raises(ConfigRefused, match="supervisor.odom_timeout_s"):
        svc.apply_config({"supervisor": {"odom_timeout_s": 0.5}})


def test_the_readme_table_is_the_one_the_model_prints():
    text = README.read_text()
    table = text.split("<!-- liveness:start -->\n", 1)[1].split("<!-- liveness:end -->", 1)[0]
    assert table == liveness_table()
