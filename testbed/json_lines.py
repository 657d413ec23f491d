"""Progress of a test or benchmark child process as JSON lines on stdout, which its parent parses.

One write a line: the child's stdout and stderr usually share the parent's pipe, and ``print`` writes the text
and its newline apart, so a log line from another thread could land between them and spoil the JSON.
"""
from __future__ import annotations

import json
import sys


def say(**fields) -> None:
    """One JSON object, one line, flushed."""
    sys.stdout.write(json.dumps(fields) + "\n")
    sys.stdout.flush()
