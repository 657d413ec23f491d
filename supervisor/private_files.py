"""Files only the service's user reads: the event log and the recordings say where the robot was and what its
camera saw, so they are written 0600 in folders made 0700 (the systemd unit adds ``UMask=0077``)."""
from __future__ import annotations

import os
from pathlib import Path


def private_dir(path: str | Path) -> Path:
    """Make ``path`` and its missing parents 0700 (``mkdir``'s mode passes through the umask: chmod after).
    A folder that was already there keeps its mode: it may be the operator's (the working directory)."""
    p = Path(path)
    for d in reversed([d for d in (p, *p.parents) if not d.exists()]):
        d.mkdir(mode=0o700, exist_ok=True)
        os.chmod(d, 0o700)
    return p


def private_file(path: str | Path) -> Path:
    """Create ``path`` (and its missing folders, 0700) as an empty 0600 file, or make the existing one 0600;
    a symlink there is refused (OSError), so the file written is never someone else's."""
    p = Path(path)
    private_dir(p.parent)
    fd = os.open(p, os.O_WRONLY | os.O_CREAT | os.O_NOFOLLOW, 0o600)
    try:
        os.fchmod(fd, 0o600)
    finally:
        os.close(fd)
    return p


def open_private(path: str | Path):
    """``path`` opened for writing as a new 0600 file (truncated if there), never through a symlink."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_NOFOLLOW, 0o600)
    try:
        os.fchmod(fd, 0o600)
        return os.fdopen(fd, "wb")
    except BaseException:
        os.close(fd)
        raise
