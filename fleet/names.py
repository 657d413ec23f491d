"""What the fleet accepts as a robot's name, and how a URL is named in a message (never with its password)."""
from __future__ import annotations

import re
from urllib.parse import urlsplit, urlunsplit

#: A robot's name is a key in the database and a folder in the object store: letters, digits, ``_`` and ``-``.
ROBOT_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_-]{0,62}$")


def check_robot(name: str) -> str:
    """The name, or ValueError saying why it is refused (it becomes an object-store path: no ``/`` or ``..``)."""
    if not isinstance(name, str) or not ROBOT_NAME.match(name):
        raise ValueError(f"robot name {name!r} is not a safe identifier (a letter, then up to 62 letters, "
                         "digits, '_' or '-')")
    return name


def redact(url: str) -> str:
    """``url`` with any password replaced by ``***``, for messages and logs."""
    try:
        parts = urlsplit(url)
    except ValueError:
        return "<unparsable URL>"
    if parts.password is None:
        return url
    user = parts.username or ""
    host = parts.hostname or ""
    netloc = f"{user}:***@{host}" + (f":{parts.port}" if parts.port else "")
    return urlunsplit((parts.scheme, netloc, parts.path, parts.query, parts.fragment))
