"""The JSON form round-trips every value type and rejects malformed input with ValueError."""
import dataclasses
import json
import math

import pytest

from perception import codec
from perception.types import Box, Forecast, Prediction, RobotState, Token, Track, TrackState


def _track():
    return Track(7, "person", True, True, TrackState.CONFIRMED, (1.0, 2.0), (0.5, -0.5), (0.1, 0.0),
                 (0.01, 0.0, 0.0, 0.01), 5, 0, 1.2, 10.0, 120, 0.9)


def test_round_trip_through_json():
    tok = Token("person", 0.9, Box(10, 20, 30, 40), 1.5, (0.1, 0.2, 3.0), (3.0, -0.1, 0.3), 80, 1234.0, 55)
    tr = _track()
    fc = Forecast(7, (Prediction(7, 1.0, (1.5, 1.5), 0.3, (0.2, 0.0), 1.9, False),), 2.5, 0.3, True, 0.5)
    rb = RobotState(1, 2, 0.3, 0.5, 0.1, 9.0)
    assert codec.decode_token(json.loads(json.dumps(codec.encode(tok)))) == tok
    assert codec.decode_track(json.loads(json.dumps(codec.encode(tr)))) == tr
    assert codec.decode_forecast(json.loads(json.dumps(codec.encode(fc)))) == fc
    assert codec.decode_robot(json.loads(json.dumps(codec.encode(rb)))) == rb
    enc = codec.encode(tr)
    assert math.isclose(enc["speed_mps"], math.hypot(0.5, 0.5))


@pytest.mark.parametrize("mutate", [
    lambda d: d.pop("position"),
    lambda d: d.__setitem__("position", [1.0]),
    lambda d: d.__setitem__("velocity", [float("nan"), 0.0]),
    lambda d: d.__setitem__("state", "flying"),
    lambda d: d.__setitem__("age_s", "old"),
])
def test_malformed_track_is_a_value_error(mutate):
    d = codec.encode(_track())
    mutate(d)
    with pytest.raises(ValueError):
        codec.decode_track(d)


def _frame():
    from perception.types import Frame

    tok = Token("person", 0.9, Box(10, 20, 30, 40), 1.5, (0.1, 0.2, 3.0), (3.0, -0.1, 0.3), 80, 1234.0, 55)
    fc = Forecast(7, (Prediction(7, 1.0, (1.5, 1.5), 0.3, (0.2, 0.0), 1.9, False),), 2.5, 0.3, True, 0.5)
    return Frame(1.5, (tok,), (_track(),), (fc,), RobotState(1, 2, 0.3, 0.5, 0.1, 1.5),
                 {"detector": 8.0, "total": 11.5})


def test_frame_message_round_trips_and_tokens_are_optional():
    frame = _frame()
    msg = json.loads(json.dumps(codec.encode_frame(frame, "map")))
    assert msg["frame_id"] == "map" and "tokens" not in msg and msg["tracks"][0]["speed_mps"] > 0
    back = codec.decode_frame(msg)
    assert back.tracks == frame.tracks and back.forecasts == frame.forecasts and back.robot == frame.robot
    assert back.tokens == () and back.timings_ms == frame.timings_ms and back.stamp_s == 1.5
    assert codec.decode_frame(json.loads(json.dumps(codec.encode_frame(frame, tokens=True)))) == frame
    tokens_only = codec.decode_frame(json.loads(json.dumps(codec.encode_tokens(frame))))
    assert tokens_only.tokens == frame.tokens and tokens_only.tracks == () and tokens_only.robot is None
    coasted = dataclasses.replace(frame, tokens=(), detected=False)
    assert msg["detected"] is True and codec.decode_frame(json.loads(json.dumps(codec.encode_frame(coasted)))) == coasted


@pytest.mark.parametrize("mutate", [
    lambda d: d.pop("stamp_s"),
    lambda d: d.__setitem__("tracks", {"id": 1}),
    lambda d: d["tracks"][0].pop("id"),
    lambda d: d["forecasts"][0].__setitem__("predictions", [{"horizon_s": 1.0}]),
    lambda d: d.__setitem__("robot", {"x": 1.0}),
    lambda d: d.__setitem__("timings_ms", [1, 2]),
])
def test_malformed_frame_message_is_a_value_error(mutate):
    d = json.loads(json.dumps(codec.encode_frame(_frame())))
    mutate(d)
    with pytest.raises(ValueError):
        codec.decode_frame(d)


FIVE_MB = "x" * (5 * 1024 * 1024)


@pytest.mark.parametrize("mutate, says", [
    (lambda d: d["tracks"][0].__setitem__("id", 2**63), "id: an integer outside"),
    (lambda d: d["tracks"][0].__setitem__("id", -2**63 - 1), "id: an integer outside"),
    (lambda d: d["tracks"][0].__setitem__("hits", 10**400), "hits: an integer outside"),
    (lambda d: d["forecasts"][0].__setitem__("track_id", 2**53), "track_id: an integer outside"),
    (lambda d: d["forecasts"][0]["predictions"][0].__setitem__("track_id", 2**64), "track_id"),
    (lambda d: d["tokens"][0].__setitem__("valid_points", 2**63), "valid_points"),
    (lambda d: d["tracks"][0].__setitem__("class_name", FIVE_MB), "class_name: 5242880 characters"),
    (lambda d: d["tokens"][0].__setitem__("class_name", FIVE_MB), "class_name: 5242880 characters"),
    (lambda d: d.__setitem__("timings_ms", {f"stage{i}": 1.0 for i in range(200_000)}), "200000 timings_ms"),
    (lambda d: d.__setitem__("timings_ms", {FIVE_MB: 1.0}), "a timings_ms name of 5242880 characters"),
])
def test_ids_names_and_timings_are_bounded_at_the_decoder(mutate, says):
    """What the gate keeps (ids in the log, names in every status snapshot and metric label) is refused past
    what SQLite and JSON hold, or past a size no perception node sends: one clear ValueError."""
    d = json.loads(json.dumps(codec.encode_frame(_frame(), tokens=True)))
    mutate(d)
    with pytest.raises(ValueError, match=says):
        codec.decode_frame(json.loads(json.dumps(d)))


def test_the_bounds_themselves_are_accepted():
    d = json.loads(json.dumps(codec.encode_frame(_frame(), tokens=True)))
    d["tracks"][0]["id"] = codec.MAX_INT
    d["tracks"][0]["class_name"] = "n" * codec.MAX_NAME_CHARS
    d["timings_ms"] = {"t" * codec.MAX_NAME_CHARS: 1.0, **{f"s{i}": float(i) for i in range(codec.MAX_TIMINGS - 1)}}
    frame = codec.decode_frame(d)
    assert frame.tracks[0].id == 2**53 - 1 and len(frame.timings_ms) == codec.MAX_TIMINGS


def test_json_safe_nulls_every_non_finite_number_and_returns_a_clean_value_itself():
    clean = {"a": [1.0, 2], "b": {"c": "x"}}
    assert codec.json_safe(clean) is clean
    dirty = {"a": [1.0, math.nan, (math.inf, -math.inf)], "b": {"c": math.nan}, 3: None, ("t", 1): 1.5}
    out = codec.json_safe(dirty)
    assert out == {"a": [1.0, None, [None, None]], "b": {"c": None}, 3: None, "('t', 1)": 1.5}
    assert math.isnan(dirty["b"]["c"])  # a copy: the caller's value is left as it was
    json.dumps(out, allow_nan=False)
