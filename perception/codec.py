"""JSON-ready dicts <-> the value types, so the tracks topic, the API and the event log share one form.

The papers publish their tokens as text on a topic; we publish JSON built here. ``decode_*`` validates
what it reads (types, finiteness) and raises ValueError on a malformed message, never returns half a value.
"""
from __future__ import annotations

import dataclasses
import json
import math
from typing import Any, Mapping, Sequence

from perception.types import Box, CameraView, Forecast, Frame, Prediction, RobotState, Token, Track, TrackState


#: Longest list a decoded message may hold (tokens, tracks, forecasts, predictions): the detector keeps
#: 300 detections, so a longer list is a broken or hostile publisher, refused before any decoding work.
MAX_ITEMS = 10_000
#: Largest integer a decoded message may hold (ids, counts): JSON readers (the dashboard) hold integers
#: exactly only to 2**53 - 1, well inside SQLite's signed 64 bits; past it a track id would break the log.
MAX_INT = 2**53 - 1
#: Longest class name, and most and longest ``timings_ms`` entries: the gate keeps them in every status
#: snapshot (20 Hz) and in metric labels, so a hostile publisher must not grow them (COCO's longest name
#: has 14 characters; perception reports about ten stages).
MAX_NAME_CHARS = 64
MAX_TIMINGS = 64


def _finite_number(v) -> bool:
    try:
        return math.isfinite(v)
    except OverflowError:
        return False


#: Field names per dataclass type, looked up once: ``dataclasses.fields`` per value was most of the cost
#: of encoding a frame (served by /tracks at up to 20 Hz, published on the tracks topic at 15 Hz).
_FIELDS: dict[type, tuple[str, ...]] = {}


def _plain(value: Any) -> Any:
    t = type(value)
    if t is float:
        return value if value - value == 0.0 else None  # nan - nan and inf - inf are nan
    if t is int or t is str or t is bool or value is None:
        return value
    if t is list or t is tuple:
        return [_plain(v) for v in value]
    names = _FIELDS.get(t)
    if names is None and dataclasses.is_dataclass(value) and not isinstance(value, type):
        names = _FIELDS[t] = tuple(f.name for f in dataclasses.fields(value))
    if names is not None:
        return {n: _plain(getattr(value, n)) for n in names}
    if isinstance(value, TrackState):
        return value.value
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):  # float subclasses (numpy.float64)
        return None
    return value


def json_safe(value: Any) -> Any:
    """``value`` as strict JSON can carry it: every non-finite float (JSON has no NaN or inf) becomes None,
    so one bad number never fails a response or loses a batch; a key json cannot write becomes its str().

    Nearly every value has none: a C-speed strict ``json.dumps`` proves it and the value is returned as it
    is (for 50 tracks: 0.3 ms instead of 3 ms of walking it in Python); else a copy."""
    try:
        json.dumps(value, allow_nan=False)
        return value
    except (ValueError, TypeError, RecursionError):  # a NaN/inf somewhere, or a type json does not know
        return _finite_copy(value)


def _finite_copy(value: Any) -> Any:
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k if k is None or isinstance(k, (str, int, float)) else str(k): _finite_copy(v)
                for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite_copy(v) for v in value]
    return value


def encode(value: Any) -> Any:
    """Any value type (or a list of them) -> plain JSON-ready structure, NaN/inf as None (so strict JSON
    can carry it). Tracks gain derived fields."""
    out = _plain(value)
    if isinstance(value, Track):
        out.update(speed_mps=_plain(value.speed_mps), heading_rad=_plain(value.heading_rad),
                   accel_mps2=_plain(value.accel_mps2))
    return out


def encode_scene(tracks: Sequence[Track], forecasts: Mapping[int, Forecast]) -> list[dict]:
    """Tracks in codec form, each with its ``forecast`` (or None): what GET /tracks serves."""
    return [{**encode(t), "forecast": encode(forecasts[t.id]) if t.id in forecasts else None} for t in tracks]


def _real(v: Any, key: str) -> float:
    """``v`` as a finite float, or ValueError naming ``key``. The common JSON cases (float, int) first:
    a tracks message holds ~2000 numbers, parsed on the supervisor's side of every frame."""
    t = type(v)
    if t is float:
        if v - v == 0.0:  # finite: inf - inf and nan - nan are nan
            return v
    elif t is not bool and isinstance(v, (int, float)):  # int, numpy scalars and other subclasses
        try:  # an int past float range (JSON allows 1e400 as an integer) overflows: not usable either
            f = float(v)
        except OverflowError:
            f = math.inf
        if math.isfinite(f):
            return f
    raise ValueError(f"{key}: expected a finite number, got {v!r:.80}")


def _int(v: Any, key: str) -> int:
    """``v`` as an int within +-MAX_INT, or ValueError naming ``key``."""
    i = int(v)
    if not -MAX_INT <= i <= MAX_INT:
        raise ValueError(f"{key}: an integer outside +-(2**53 - 1)")  # (its repr can be 4300 digits)
    return i


def _name(d: dict, key: str) -> str:
    """``d[key]`` as a string of at most MAX_NAME_CHARS characters, or ValueError naming ``key``."""
    v = str(d[key])
    if len(v) > MAX_NAME_CHARS:
        raise ValueError(f"{key}: {len(v)} characters, more than {MAX_NAME_CHARS}")
    return v


def _timings(d: dict) -> dict:
    """The message's ``timings_ms``: at most MAX_TIMINGS names of at most MAX_NAME_CHARS characters."""
    timings = d.get("timings_ms") or {}
    if not isinstance(timings, dict):
        raise ValueError("malformed frame: timings_ms must be an object")
    if len(timings) > MAX_TIMINGS:
        raise ValueError(f"malformed frame: {len(timings)} timings_ms entries, more than {MAX_TIMINGS}")
    out = {}
    for k, v in timings.items():
        if isinstance(v, (int, float)) and not isinstance(v, bool) and _finite_number(v):
            if len(str(k)) > MAX_NAME_CHARS:
                raise ValueError(f"malformed frame: a timings_ms name of {len(str(k))} characters, "
                                 f"more than {MAX_NAME_CHARS}")
            out[str(k)] = _num(timings, k)
    return out


def _num(d: dict, key: str) -> float:
    return _real(d[key], key)


def _num_or(d: dict, key: str, default: float) -> float:
    return default if d.get(key) is None else _num(d, key)


def _vec(d: dict, key: str, n: int) -> tuple:
    v = d[key]
    if not isinstance(v, (list, tuple)) or len(v) != n:
        raise ValueError(f"{key}: expected {n} numbers, got {v!r:.200}")
    return tuple([_real(x, key) for x in v])


def _bounded(v, key: str):
    if not isinstance(v, (list, tuple)):
        raise ValueError(f"{key}: expected a list, got {type(v).__name__}")
    if len(v) > MAX_ITEMS:
        raise ValueError(f"{key}: {len(v)} items, more than {MAX_ITEMS}")
    return v


def _opt_vec(d: dict, key: str, n: int):
    return None if d.get(key) is None else _vec(d, key, n)


def decode_token(d: dict) -> Token:
    try:
        b = d["box"]
        return Token(
            class_name=_name(d, "class_name"), score=_num(d, "score"),
            box=Box(_num(b, "cx"), _num(b, "cy"), _num(b, "w"), _num(b, "h")), stamp_s=_num(d, "stamp_s"),
            position_cam=_opt_vec(d, "position_cam", 3), position=_opt_vec(d, "position", 3),
            hist_peak=_int(d.get("hist_peak", 0), "hist_peak"), hist_sum=_num_or(d, "hist_sum", 0.0),
            valid_points=_int(d.get("valid_points", 0), "valid_points"),
        )
    except (KeyError, TypeError, OverflowError) as err:  # int(inf), float(10**400)
        raise ValueError(f"malformed token: {err!r}") from None


def decode_track(d: dict) -> Track:
    try:
        return Track(
            id=_int(d["id"], "id"), class_name=_name(d, "class_name"), dynamic=bool(d["dynamic"]), alive=bool(d["alive"]),
            state=TrackState(d["state"]), position=_vec(d, "position", 2), velocity=_vec(d, "velocity", 2),
            accel=_vec(d, "accel", 2), covariance=_vec(d, "covariance", 4), hits=_int(d["hits"], "hits"),
            misses=_int(d["misses"], "misses"), age_s=_num(d, "age_s"), last_stamp_s=_num(d, "last_stamp_s"),
            hist_peak=_int(d.get("hist_peak", 0), "hist_peak"), z_m=_num_or(d, "z_m", 0.0), moving=bool(d.get("moving", True)),
            filter_velocity=_opt_vec(d, "filter_velocity", 2),
        )
    except (KeyError, TypeError, OverflowError) as err:  # int(inf), float(10**400)
        raise ValueError(f"malformed track: {err!r}") from None


def decode_forecast(d: dict) -> Forecast:
    try:
        preds = tuple(
            Prediction(
                track_id=_int(p["track_id"], "track_id"), horizon_s=_num(p, "horizon_s"), position=_vec(p, "position", 2),
                sigma_m=_num(p, "sigma_m"), robot_position=_vec(p, "robot_position", 2),
                distance_m=_num(p, "distance_m"), collision=bool(p["collision"]),
            )
            for p in _bounded(d["predictions"], "predictions")
        )
        return Forecast(
            track_id=_int(d["track_id"], "track_id"), predictions=preds, cpa_time_s=_num(d, "cpa_time_s"),
            cpa_distance_m=_num(d, "cpa_distance_m"), cpa_collision=bool(d["cpa_collision"]),
            threshold_m=_num(d, "threshold_m"),
        )
    except (KeyError, TypeError, OverflowError) as err:  # int(inf), float(10**400)
        raise ValueError(f"malformed forecast: {err!r}") from None


def decode_robot(d: dict) -> RobotState:
    try:
        return RobotState(*(_num(d, k) for k in ("x", "y", "yaw", "v_mps", "w_radps", "stamp_s")))
    except (KeyError, TypeError, OverflowError) as err:  # int(inf), float(10**400)
        raise ValueError(f"malformed robot state: {err!r}") from None


def encode_frame(frame: Frame, frame_id: str = "odom", tokens: bool = False) -> dict:
    """The tracks message of one frame: robot state, tracks (with derived fields) and their forecasts.

    ``{"stamp_s", "frame_id", "robot", "tracks": [...], "forecasts": [...], "timings_ms", "detected"}``, plus
    ``"tokens": [...]`` when ``tokens`` (the tokens topic sends ``{"stamp_s", "frame_id", "tokens"}``).
    """
    out = {"stamp_s": frame.stamp_s, "frame_id": frame_id,
           "robot": None if frame.robot is None else encode(frame.robot),
           "tracks": [encode(t) for t in frame.tracks], "forecasts": [encode(f) for f in frame.forecasts],
           "timings_ms": {k: _plain(float(v)) for k, v in frame.timings_ms.items()},
           "detected": frame.detected, "view": None if frame.view is None else encode(frame.view)}
    if tokens:
        out["tokens"] = [encode(t) for t in frame.tokens]
    return out


def encode_tokens(frame: Frame, frame_id: str = "odom") -> dict:
    """The tokens message of one frame (the papers' textual lexical topic)."""
    return {"stamp_s": frame.stamp_s, "frame_id": frame_id, "tokens": [encode(t) for t in frame.tokens]}


def decode_frame(d: dict) -> Frame:
    """A tracks (or tokens) message -> Frame; absent lists are empty, ``robot`` may be null."""
    if not isinstance(d, dict):
        raise ValueError(f"malformed frame: expected an object, got {type(d).__name__}")
    try:
        lists = {k: d.get(k) or [] for k in ("tokens", "tracks", "forecasts")}
        for k, v in lists.items():
            if not isinstance(v, list):
                raise ValueError(f"malformed frame: {k} must be a list")
            if len(v) > MAX_ITEMS:
                raise ValueError(f"malformed frame: {len(v)} {k}, more than {MAX_ITEMS}")
        timings = _timings(d)
        return Frame(stamp_s=_num(d, "stamp_s"), tokens=tuple(decode_token(t) for t in lists["tokens"]),
                     tracks=tuple(decode_track(t) for t in lists["tracks"]),
                     forecasts=tuple(decode_forecast(f) for f in lists["forecasts"]),
                     robot=None if d.get("robot") is None else decode_robot(d["robot"]),
                     timings_ms=timings,
                     detected=bool(d.get("detected", True)),
                     view=None if d.get("view") is None else decode_view(d["view"]))
    except (KeyError, TypeError, OverflowError) as err:  # int(inf), float(10**400)
        raise ValueError(f"malformed frame: {err!r}") from None


def decode_view(d: dict) -> CameraView:
    """A frame's ``view`` (the camera and the sector it saw); a field of the wrong kind is a ValueError."""
    if not isinstance(d, dict):
        raise ValueError(f"malformed view: expected an object, got {type(d).__name__}")
    try:
        view = CameraView(camera=_name(d, "camera"), stamp_s=_num(d, "stamp_s"), x=_num(d, "x"), y=_num(d, "y"),
                          yaw=_num(d, "yaw"), half_fov_rad=_num(d, "half_fov_rad"), range_m=_num(d, "range_m"))
    except (KeyError, TypeError, OverflowError) as err:
        raise ValueError(f"malformed view: {err!r}") from None
    if not (0.0 < view.half_fov_rad <= math.pi and 0.0 < view.range_m <= 1000.0):
        raise ValueError(f"malformed view: half_fov_rad {view.half_fov_rad} (0, pi], range_m {view.range_m} (0, 1000]")
    return view
