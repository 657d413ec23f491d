"""Two CPython settings for a process whose job is to answer a command within milliseconds, and thread names.

- ``freeze_startup_heap()``: a running node holds ~110k long-lived objects from its imports (rclpy, numpy,
  onnxruntime, pydantic) and start-up. A full (generation 2) garbage collection walks all of them and
  stops every thread while it does: measured here 68 ms per pass, one pass every ~7 s with 50 tracks at
  15 Hz, which made the gate's p99 under load. ``gc.freeze()`` moves them to a permanent generation that
  collections skip, so a full pass walks only what the run itself keeps: 0.8 ms. Garbage made later is
  still collected.
- ``shorten_gil_switch()``: a thread that wants the interpreter lock waits up to ``sys.getswitchinterval()``
  (5 ms by default) for the thread holding it, e.g. the one parsing a 50-track message. 1 ms bounds that
  wait for the command callback at the cost of more frequent switches for the others.

- ``name_os_thread(name)``: the kernel's name of the calling thread (``/proc/PID/task/TID/comm``, ``top -H``),
  so that a benchmark or an operator sees which thread spends the CPU; Python's thread names stay inside Python.

Measured with benchmarks/load.py (50 tracks at 15 Hz, 20 Hz commands, 200 API req/s, 2 cores): the gate's
worst answer fell from 55-77 ms to 9-13 ms.
"""
from __future__ import annotations

import ctypes
import gc
import sys

GIL_SWITCH_S = 0.001


def freeze_startup_heap() -> int:
    """Collect once, then freeze what survives; returns how many objects are now frozen."""
    gc.collect()
    gc.freeze()
    return gc.get_freeze_count()


def shorten_gil_switch(interval_s: float = GIL_SWITCH_S) -> None:
    sys.setswitchinterval(interval_s)


_PR_SET_NAME = 15


def name_os_thread(name: str) -> None:
    """Name the calling thread for the kernel (at most 15 bytes; Linux only, elsewhere nothing happens)."""
    try:
        ctypes.CDLL(None).prctl(_PR_SET_NAME, name.encode()[:15], 0, 0, 0)
    except (OSError, AttributeError):
        pass
