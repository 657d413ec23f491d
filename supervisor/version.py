"""The installed product's version: one answer for `deepspatial --version`, the API's /health and its OpenAPI page."""
from __future__ import annotations

import functools
from importlib import metadata

#: What a source tree that was never installed reports (PEP 440: a local label on 0.0.0).
UNINSTALLED = "0.0.0+unknown"


@functools.cache  # /health asks on every call; the installed distribution does not change under a process
def package_version() -> str:
    try:
        return metadata.version("deepspatial")
    except metadata.PackageNotFoundError:
        return UNINSTALLED
