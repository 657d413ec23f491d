"""Process settings of the background children: every thread below the gate, the running ones too."""
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

pytestmark = pytest.mark.skipif(not os.path.isdir("/proc/self/task"), reason="per-thread priorities: Linux")

ROOT = Path(__file__).resolve().parents[3]
CHILD = textwrap.dedent("""
    import json, os, sys, threading
    from supervisor.process_tuning import lower_priority
    started = threading.Event()
    threading.Thread(target=lambda: (started.set(), threading.Event().wait()), daemon=True).start()
    started.wait()   # a thread running before, as numpy's are after the imports
    lower_priority(5, idle=sys.argv[1] == "idle")
    threading.Thread(target=threading.Event().wait, daemon=True).start()   # and one started after
    tids = [int(t) for t in os.listdir("/proc/self/task")]
    print(json.dumps({"threads": len(tids), "nice": sorted({os.getpriority(os.PRIO_PROCESS, t) for t in tids}),
                      "policy": sorted({os.sched_getscheduler(t) for t in tids})}))
""")


def _child(mode: str) -> dict:
    out = subprocess.run([sys.executable, "-c", CHILD, mode], capture_output=True, text=True, check=True,
                         cwd=ROOT, timeout=60)
    return json.loads(out.stdout)


@pytest.mark.parametrize("mode, policy", [("idle", os.SCHED_IDLE), ("nice", os.SCHED_OTHER)])
def test_every_thread_running_before_and_started_after_is_lowered_and_idle_when_asked(mode, policy):
    got = _child(mode)
    assert got["threads"] >= 3
    assert got["nice"] == [min(19, os.getpriority(os.PRIO_PROCESS, 0) + 5)]
    assert got["policy"] == [policy]
