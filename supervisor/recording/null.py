"""What the service needs of an episode recorder (``Recorder``), and the one that records nothing.

With ``recording.enabled: false`` the composition root (supervisor/build.py) hands the service a
``NullRecorder``, so the service calls its recorder unconditionally and never asks whether it has one.
"""
from __future__ import annotations

from typing import Optional, Protocol

from supervisor.config import RecordingConfig


class Recorder(Protocol):
    """The service's side of supervisor.recording.recorder.EpisodeRecorder."""

    def start(self) -> None: ...

    def close(self, timeout_s: float = 10.0) -> None: ...

    def configure(self, cfg: RecordingConfig) -> None: ...

    def add_frame(self, stamp_s: float, rgb) -> None: ...

    def episode_opened(self, stamp_s: float, key: str) -> Optional[str]:
        """Plan the recording around an episode; its file path, or None when none will be written."""

    def poll(self) -> None: ...

    def health(self) -> dict: ...


class NullRecorder:
    """Recording is off: nothing kept, nothing written, and /status says so."""

    def start(self) -> None:
        pass

    def close(self, timeout_s: float = 10.0) -> None:
        pass

    def configure(self, cfg: RecordingConfig) -> None:
        pass

    def add_frame(self, stamp_s: float, rgb) -> None:
        pass

    def episode_opened(self, stamp_s: float, key: str) -> Optional[str]:
        return None

    def poll(self) -> None:
        pass

    def flush(self, timeout_s: float = 10.0) -> bool:
        return True

    def health(self) -> dict:
        return {"enabled": False}
