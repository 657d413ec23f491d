"""JSON cannot carry NaN or infinity: the API sends null for them rather than failing the response."""
from __future__ import annotations

import math
from typing import Any


def finite(value: Any) -> Any:
    """A copy of a JSON-ready structure with every non-finite float replaced by None."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [finite(v) for v in value]
    return value
