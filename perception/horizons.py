"""The prediction horizons (s): one default and one bound for every part that takes them.

The config (``prediction.horizons_s``), the forecaster, the adaptive predictor, the trajectory evaluation
and its CLI all read these, so a horizon list one of them accepts is accepted by all of them.
"""
from __future__ import annotations

import math
from typing import Iterable

#: The papers' 1, 3 and 5 s (SPEC 3.4).
DEFAULT_HORIZONS_S: tuple[float, ...] = (1.0, 3.0, 5.0)
#: Beyond a minute a pedestrian forecast says nothing; 0 is "now".
MAX_HORIZON_S = 60.0


def check_horizons(values: Iterable[float]) -> list[float]:
    """``values`` sorted and distinct as floats; ValueError unless at least one, each finite in [0, 60] s."""
    try:
        hs = sorted({float(h) for h in values})
    except (TypeError, ValueError):
        raise ValueError(f"horizons must be numbers (s), got {values!r}") from None
    if not hs:
        raise ValueError("horizons: at least one is needed")
    if any(not math.isfinite(h) or not 0.0 <= h <= MAX_HORIZON_S for h in hs):
        raise ValueError(f"horizons must be finite, between 0 and {MAX_HORIZON_S:g} s, got {hs!r}")
    return hs
