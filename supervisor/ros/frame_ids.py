"""Frame-id checks of the inputs: a mismatch is a warning naming both frames, logged once per pair.

The nodes do not transform (no tf2 on the PyPI wheels): they assume the depth image is aligned to the colour
image, the camera info describes the colour camera, and odometry's twist is the base's (``child_frame_id``
= ``ros.base_frame_id``). A message that says otherwise is still used, but nobody should have to find that
out from wrong distances.
"""
from __future__ import annotations

import threading
from typing import Optional


class FrameIdCheck:
    """Compares frame ids and remembers which mismatches it already reported."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._reported: set[tuple[str, str, str]] = set()
        #: the latest mismatch text, for diagnostics ("" when none was seen)
        self.last_warning = ""

    def check(self, what: str, got: str, expected: str, expected_of: str) -> Optional[str]:
        """The warning text the first time ``what`` has frame ``got`` where ``expected`` (``expected_of``'s
        frame) was due; None when they agree or the pair was reported before."""
        if got == expected:
            return None
        text = f"{what} has frame_id {got!r}, expected {expected!r} ({expected_of})"
        with self._lock:
            self.last_warning = text
            key = (what, got, expected)
            if key in self._reported:
                return None
            self._reported.add(key)
        return text
