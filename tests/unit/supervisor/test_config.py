"""The one config model: default file loads, bad values are rejected naming the key, patches are atomic."""
import pytest

from supervisor import config as cfg


def test_default_yaml_loads_and_matches_model_defaults():
    assert cfg.load() == cfg.Config()


@pytest.mark.parametrize(
    "patch, key",
    [
        ({"collision": {"threshold_m": -1}}, "collision.threshold_m"),
        ({"prediction": {"horizons_s": []}}, "prediction.horizons_s"),
        ({"prediction": {"horizons_s": [1, float("nan")]}}, "prediction.horizons_s"),
        ({"tracker": {"kind": "magic"}}, "tracker.kind"),
        ({"supervisor": {"perception_timeout_s": 0}}, "supervisor.perception_timeout_s"),
        ({"api": {"cors_origins": ["*"]}}, "api.cors_origins"),
        ({"camera": {"min_range_m": 7.0}}, "camera"),
        ({"policy": {"nmae": "paper"}}, "policy.nmae"),
        ({"detector": {"input_size": 417}}, "detector.input_size"),
    ],
)
def test_bad_value_is_rejected_naming_the_key(patch, key):
    base = cfg.Config()
    with pytest.raises(cfg.ConfigError, match=key.replace(".", r"\.")):
        cfg.merge(base, patch)
    assert base == cfg.Config()  # nothing changed


def test_bad_file_names_file_and_key(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text("lexical:\n  crop_fraction: 2.0\n")
    with pytest.raises(cfg.ConfigError) as err:
        cfg.load(p)
    assert "lexical.crop_fraction" in str(err.value) and str(p) in str(err.value)


def test_missing_file_is_an_error(tmp_path):
    with pytest.raises(cfg.ConfigError, match="no such config file"):
        cfg.load(tmp_path / "absent.yaml")


def test_merge_is_deep_and_returns_a_new_model():
    base = cfg.Config()
    new = cfg.merge(base, {"collision": {"threshold_m": 0.8}, "prediction": {"horizons_s": [5, 1]}})
    assert new.collision.threshold_m == 0.8
    assert new.collision.alive_threshold_m == base.collision.alive_threshold_m
    assert new.prediction.horizons_s == [1.0, 5.0]
    assert base.collision.threshold_m == 0.5


def test_dotted_keys_round_trip_and_name_a_conflict():
    """The dotted names of ROS parameters and config events: flatten and unflatten are inverses."""
    tree = cfg.Config().model_dump()
    flat = cfg.flatten(tree)
    assert flat["supervisor.resume_hold_s"] == cfg.Config().supervisor.resume_hold_s and "supervisor" not in flat
    empty = {f"{k}.{kk}" for k, v in tree.items() for kk, vv in v.items() if vv == {}}   # no leaf to carry
    assert empty == {"collision.class_thresholds_m"}
    assert cfg.merge(cfg.Config(), cfg.unflatten(flat)) == cfg.Config()
    assert cfg.merge(cfg.Config(), cfg.unflatten({"policy.kind": "ttc"})).policy.kind == "ttc"
    with pytest.raises(cfg.ConfigError, match="a.b.c: b is a value"):
        cfg.unflatten({"a.b": 1, "a.b.c": 2})


def test_every_choice_has_one_shape_in_the_shipped_file():
    """tracker, prediction and policy: ``kind`` selects, and every other key is a kind's own section (the
    prediction horizons aside), so no setting of one implementation sits beside another's."""
    import yaml

    from perception.prediction import PREDICTORS
    from perception.tracking import TRACKERS
    from policies.registry import POLICIES

    raw = yaml.safe_load(cfg.DEFAULT_CONFIG_PATH.read_text())
    for section, registry, extra in (("tracker", TRACKERS, set()), ("prediction", PREDICTORS, {"horizons_s"}),
                                     ("policy", POLICIES, set())):
        assert raw[section]["kind"] in registry
        assert set(raw[section]) - {"kind"} - extra <= set(registry), section
        assert all(isinstance(raw[section][k], dict) for k in set(raw[section]) - {"kind"} - extra), section
