"""REST API and dashboard over the supervisor snapshot."""
from importlib import metadata as _metadata

try:
    __version__ = _metadata.version("deepspatial")
except _metadata.PackageNotFoundError:  # running from a source tree that was never installed
    __version__ = "0.0.0"
