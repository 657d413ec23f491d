"""The JSON form round-trips every value type and rejects malformed input with ValueError."""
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
