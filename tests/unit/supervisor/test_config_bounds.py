"""Every bound of the one config model, found by walking the model itself (issue 7): a value just outside
each ge/gt/le/lt/multiple_of/Literal bound is rejected with the dotted key named, the boundary itself is
accepted; NaN / inf and unknown keys are refused at every nesting level; a bad file fails the CLI at start
with exit 2, the key and the reason on stderr."""
from __future__ import annotations

import math
import subprocess
import sys
import typing
from pathlib import Path

import annotated_types as at
import pytest
import yaml
from pydantic import BaseModel

from supervisor.config import Config, ConfigError, validate

ROOT = Path(__file__).resolve().parents[3]


def _unwrap(annotation):
    """Optional[X] -> X."""
    if typing.get_origin(annotation) is typing.Union:
        args = [a for a in typing.get_args(annotation) if a is not type(None)]
        if len(args) == 1:
            return args[0]
    return annotation


def _models(model=Config, prefix=()):
    """(path, model class) for the root and every nested sub-model."""
    yield prefix, model
    for name, info in model.model_fields.items():
        ann = _unwrap(info.annotation)
        if isinstance(ann, type) and issubclass(ann, BaseModel):
            yield from _models(ann, prefix + (name,))


def _leaves():
    """(path, field name, FieldInfo, python type) of every non-model field."""
    for path, model in _models():
        for name, info in model.model_fields.items():
            ann = _unwrap(info.annotation)
            if not (isinstance(ann, type) and issubclass(ann, BaseModel)):
                yield path, name, info, ann


def _bounds():
    """(key, value, accepted?) cases from the fields' own constraints."""
    cases = []
    for path, name, info, ann in _leaves():
        key = ".".join(path + (name,))
        is_int = ann is int
        step_down = (lambda b: b - 1) if is_int else (lambda b: math.nextafter(b, -math.inf))
        step_up = (lambda b: b + 1) if is_int else (lambda b: math.nextafter(b, math.inf))
        for c in info.metadata:
            if isinstance(c, at.Ge):
                cases += [(key, c.ge, True), (key, step_down(c.ge), False)]
            elif isinstance(c, at.Gt):
                cases += [(key, c.gt, False), (key, step_up(c.gt), True)]
            elif isinstance(c, at.Le):
                cases += [(key, c.le, True), (key, step_up(c.le), False)]
            elif isinstance(c, at.Lt):
                cases += [(key, c.lt, False), (key, step_down(c.lt), True)]
            elif isinstance(c, at.MultipleOf):
                cases += [(key, info.default + 1, False)]
        if typing.get_origin(ann) is typing.Literal:
            cases += [(key, v, True) for v in typing.get_args(ann)] + [(key, "no-such-choice", False)]
    return cases


BOUNDS = _bounds()
# A boundary that another field's own rule makes unreachable, with the rule that then speaks.
CROSS = {("camera.min_range_m", 100.0): "min_range_m must be below max_range_m"}
# Companions that keep cross-field rules satisfied while one field sits at its boundary.
COMPANIONS = {"camera.min_range_m": {"max_range_m": 100.0}, "camera.max_range_m": {"min_range_m": 0.0},
              "tracker.paper.min_distance_m": {"max_distance_m": 10.0},
              "tracker.paper.max_distance_m": {"min_distance_m": 0.0}}


def _patch(key: str, value) -> dict:
    *path, leaf = key.split(".")
    d: dict = {leaf: value, **COMPANIONS.get(key, {})}
    for p in reversed(path):
        d = {p: d}
    return d


def test_the_walk_finds_the_bounded_fields():
    keys = {k for k, _, _ in BOUNDS}
    assert len(keys) > 60, sorted(keys)
    for expected in ("camera.max_range_m", "tracker.kalman.gate_chi2", "policy.ttc.min_scale", "api.port",
                     "detector.input_size", "detector.layout", "tracker.kind", "events.queue_size"):
        assert expected in keys


@pytest.mark.parametrize("key, value, accepted", BOUNDS, ids=[f"{k}={v!r}" for k, v, _ in BOUNDS])
def test_each_bound(key, value, accepted):
    if (key, value) in CROSS:
        with pytest.raises(ConfigError, match=CROSS[(key, value)]):
            validate(_patch(key, value))
        return
    if accepted:
        cfg = validate(_patch(key, value))
        obj = cfg
        for p in key.split("."):
            obj = getattr(obj, p)
        assert obj == value
    else:
        with pytest.raises(ConfigError) as err:
            validate(_patch(key, value))
        assert str(err.value).startswith(key + ":") or f"; {key}:" in str(err.value), str(err.value)


FLOAT_KEYS = [".".join(p + (n,)) for p, n, _, ann in _leaves() if ann is float]


@pytest.mark.parametrize("key", FLOAT_KEYS)
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, "fast", None, [1.0]])
def test_every_float_field_refuses_non_finite_and_wrong_types(key, bad):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        validate(_patch(key, bad))


@pytest.mark.parametrize("key, value", [("camera.translation_m", [math.nan, 0.0, 0.0]),
                                        ("camera.rpy_rad", [0.0, math.inf, 0.0]),
                                        ("prediction.horizons_s", [1.0, math.nan]),
                                        ("collision.class_thresholds_m", {"person": math.inf}),
                                        ("camera.translation_m", [0.0, 0.0])])
def test_vectors_and_maps_refuse_non_finite_entries(key, value):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        validate(_patch(key, value))


MODEL_PATHS = [p for p, _ in _models()]


@pytest.mark.parametrize("path", MODEL_PATHS, ids=[".".join(p) or "<root>" for p in MODEL_PATHS])
def test_unknown_keys_are_refused_at_every_level(path):
    key = ".".join(path + ("no_such_key",))
    with pytest.raises(ConfigError, match=rf"{key.replace('.', chr(92) + '.')}: Extra inputs are not permitted"):
        validate(_patch(key, 1))


def test_every_default_sits_inside_its_bounds():
    validate(Config().model_dump())  # the defaults pass the same validation as a file


# ---- a bad file at start: the CLI exits 2 with the key and the reason ----------------------------------------------

def _cli(*args) -> subprocess.CompletedProcess:
    exe = Path(sys.executable).with_name("deepspatial")
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "deepspatial.cli"]
    return subprocess.run(cmd + list(args), capture_output=True, text=True, timeout=60, cwd=ROOT)


@pytest.mark.parametrize("content, key, reason", [
    ({"camera": {"max_range_m": 500}}, "camera.max_range_m", "less than or equal to 100"),
    ({"tracker": {"kalman": {"gate_chi2": 0}}}, "tracker.kalman.gate_chi2", "greater than 0"),
    ({"tracker": {"kalman": {"gate_chi": 3}}}, "tracker.kalman.gate_chi", "Extra inputs are not permitted"),
    ({"policy": {"kind": "yolo"}}, "policy.kind", "Input should be"),
    ({"api": {"port": "http"}}, "api.port", "valid integer"),
    ({"camera": {"translation_m": [".nan", 0, 0]}}, "camera.translation_m.0", "finite number"),
    ({"api": {"cors_origins": ["*"]}}, "api.cors_origins", "wildcard"),
])
def test_bad_file_at_start_exits_2_naming_key_and_reason(tmp_path, content, key, reason):
    f = tmp_path / "bad.yaml"
    text = yaml.safe_dump(content).replace("'.nan'", ".nan")  # a real YAML NaN
    f.write_text(text)
    proc = _cli("config", "--config", str(f))
    assert proc.returncode == 2, (proc.returncode, proc.stdout, proc.stderr)
    assert key in proc.stderr and reason in proc.stderr, proc.stderr
    assert proc.stdout == ""


@pytest.mark.parametrize("text, reason", [("camera: [1, 2\n", "not valid YAML"), ("- 1\n- 2\n", "must be a mapping")])
def test_unparseable_file_at_start_exits_2(tmp_path, text, reason):
    f = tmp_path / "bad.yaml"
    f.write_text(text)
    proc = _cli("config", "--config", str(f))
    assert proc.returncode == 2 and reason in proc.stderr, proc.stderr


def test_missing_file_at_start_exits_2(tmp_path):
    proc = _cli("config", "--config", str(tmp_path / "nope.yaml"))
    assert proc.returncode == 2 and "no such config file" in proc.stderr, proc.stderr


def test_good_file_prints_the_config(tmp_path):
    f = tmp_path / "ok.yaml"
    f.write_text("collision:\n  threshold_m: 0.6\n")
    proc = _cli("config", "--config", str(f))
    assert proc.returncode == 0, proc.stderr
    assert '"threshold_m": 0.6' in proc.stdout
