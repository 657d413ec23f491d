"""JSON cannot carry NaN or infinity: the API sends null for them rather than failing the response."""
from __future__ import annotations

import json
import math
from typing import Any


def finite(value: Any) -> Any:
    """``value`` with every non-finite float replaced by None (a copy where one was found).

    Nearly every response has none: a strict C-speed ``json.dumps`` proves it and the value goes out as
    it is (for 50 tracks: 0.3 ms instead of 3 ms of walking it in Python)."""
    try:
        json.dumps(value, allow_nan=False)
        return value
    except (ValueError, TypeError, RecursionError):  # a NaN/inf somewhere, or a type json does not know
        return _replace(value)


def _replace(value: Any) -> Any:
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _replace(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_replace(v) for v in value]
    return value
