"""The detector's one error: a model that cannot be used, named with its path and the reason."""
from __future__ import annotations


class DetectorError(RuntimeError):
    """The model cannot be used; the message names the file and the reason."""
