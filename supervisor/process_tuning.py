"""Process settings for a process whose job is to answer within milliseconds: two of CPython's, one of the C
allocator's, and thread names.

- ``freeze_startup_heap()``: a running node holds ~110k long-lived objects from its imports (rclpy, numpy,
  onnxruntime, pydantic) and start-up. A full (generation 2) garbage collection walks all of them and
  stops every thread while it does: measured here 68 ms per pass, one pass every ~7 s with 50 tracks at
  15 Hz, which made the gate's p99 under load. ``gc.freeze()`` moves them to a permanent generation that
  collections skip, so a full pass walks only what the run itself keeps: 0.8 ms. Garbage made later is
  still collected.
- ``shorten_gil_switch()``: a thread that wants the interpreter lock waits up to ``sys.getswitchinterval()``
  (5 ms by default) for the thread holding it, e.g. the one parsing a 50-track message. 1 ms bounds that
  wait for the command callback at the cost of more frequent switches for the others.

- ``keep_freed_memory()``: glibc serves an allocation above 128 kB with a fresh ``mmap`` and gives it back on
  free, and trims a thread arena's free top back to the kernel; either way the next allocation of that size
  page-faults in every 4 kB page again. A 640x480 image is 0.9 MB and every received one is copied twice
  (DDS to rmw, rmw to a Python ``bytes``): measured here 600 minor page faults and 2.5 ms of CPU per
  received image, 0.6 ms with freed memory kept for reuse (allocations up to 32 MB from the heap, trimmed
  only above 64 MB free). The process keeps its peak heap, a few frames' worth.

- ``lower_priority(nice, idle)``: a background child (recorder, API, fleet shipper) below the gate's process.
  Linux keeps niceness and scheduling policy per thread and a new thread inherits them, but the threads already
  running when the child sets them (numpy's from the imports) do not: every one is set. ``idle``: SCHED_IDLE,
  which a waking normal thread preempts at once, where a niced thread keeps its core for the rest of its slice.

- ``name_os_thread(name)``: the kernel's name of the calling thread (``/proc/PID/task/TID/comm``, ``top -H``),
  so that a benchmark or an operator sees which thread spends the CPU; Python's thread names stay inside Python.

Measured with benchmarks/load.py (50 tracks at 15 Hz, 20 Hz commands, 200 API req/s, 2 cores): the gate's
worst answer fell from 55-77 ms to 9-13 ms.
"""
from __future__ import annotations

import ctypes
import gc
import os
import sys

GIL_SWITCH_S = 0.001


def freeze_startup_heap() -> int:
    """Collect once, then freeze what survives; returns how many objects are now frozen."""
    gc.collect()
    gc.freeze()
    return gc.get_freeze_count()


def lower_priority(nice: int, idle: bool = False) -> None:
    """Every thread of this process ``nice`` steps lower (at most 19), and at SCHED_IDLE if ``idle`` (Linux;
    elsewhere this thread's niceness only)."""
    tasks = "/proc/self/task"
    threads = [int(t) for t in os.listdir(tasks)] if os.path.isdir(tasks) else [0]
    for tid in threads:   # a thread id names one thread on Linux
        try:
            os.setpriority(os.PRIO_PROCESS, tid, min(19, os.getpriority(os.PRIO_PROCESS, tid) + nice))
            if idle and hasattr(os, "SCHED_IDLE"):
                os.sched_setscheduler(tid, os.SCHED_IDLE, os.sched_param(0))
        except ProcessLookupError:
            pass   # the thread ended meanwhile


def shorten_gil_switch(interval_s: float = GIL_SWITCH_S) -> None:
    sys.setswitchinterval(interval_s)


_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3       # mallopt parameters (malloc.h)
MMAP_THRESHOLD_BYTES = 32 << 20                     # glibc's largest allowed value on 64-bit
TRIM_THRESHOLD_BYTES = 64 << 20


def keep_freed_memory() -> bool:
    """Keep freed memory in the process for reuse (glibc; elsewhere nothing happens). True if set."""
    try:
        libc = ctypes.CDLL(None)
        return bool(libc.mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES)
                    and libc.mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES))
    except (OSError, AttributeError):
        return False


_PR_SET_NAME = 15


def name_os_thread(name: str) -> None:
    """Name the calling thread for the kernel (at most 15 bytes; Linux only, elsewhere nothing happens)."""
    try:
        ctypes.CDLL(None).prctl(_PR_SET_NAME, name.encode()[:15], 0, 0, 0)
    except (OSError, AttributeError):
        pass
