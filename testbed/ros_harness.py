"""Run ROS 2 processes for tests over a real DDS graph: isolated domains, line-wise output, bounded waits.

Nothing here sleeps and hopes: every wait is on a condition with a timeout, and a failed wait shows the
process output so the failure explains itself.
"""
from __future__ import annotations

import itertools
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Callable, Optional, Sequence

#: The checkout's root: ``python -m testbed.<name>`` children find testbed (not in the wheel) from any folder.
REPO = Path(__file__).resolve().parent.parent
_domains = itertools.count()


def new_domain_id() -> int:
    """A ROS_DOMAIN_ID unlikely to collide with another test run on this machine (1..100). Under pytest-xdist
    each worker draws from its own share of the range, so two tests running at once never share a graph."""
    workers = max(1, int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1")))
    worker = int(os.environ.get("PYTEST_XDIST_WORKER", "gw0")[2:] or 0) % workers
    span = 100 // workers
    return 1 + worker * span + (os.getpid() * 7 + next(_domains)) % span


def ros_env(domain_id: int, **extra: str) -> dict[str, str]:
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env["PYTHONUNBUFFERED"] = "1"
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(REPO), env.get("PYTHONPATH", "")) if p)
    env.update(extra)
    return env


def free_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago (for a child's API server)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def stale_age_s(reason: str, name: str) -> float:
    """The input age the state machine faulted on, read from its reason ``"<name> stale: 0.512 s > 0.5 s"``.

    Odometry is best effort: on a loaded machine the last samples sent can be lost, so the age counts from
    the newest sample the supervisor took, not the newest one the test sent."""
    m = re.search(rf"{name} stale: ([0-9.]+) s", reason)
    assert m, reason
    return float(m[1])


def wait_until(condition: Callable[[], object], timeout_s: float, interval_s: float = 0.01, what: str = "") -> object:
    """Poll ``condition`` until it returns a truthy value; raise TimeoutError naming ``what`` otherwise."""
    deadline = time.monotonic() + timeout_s
    while True:
        value = condition()
        if value:
            return value
        if time.monotonic() > deadline:
            raise TimeoutError(f"timed out after {timeout_s} s waiting for {what or condition}")
        time.sleep(interval_s)


def call_service(client, request, timeout_s: float = 10.0, resend_s: Optional[float] = 2.0, what: str = ""):
    """One answered service call, the answer returned.

    ``service_is_ready`` only says the request channel has matched: Fast DDS drops the reply when the server's
    reply writer has not yet matched this client's reader (rmw_fastrtps#842, the race Nav2's lifecycle
    manager meets at bring-up). A request that may be repeated is sent again every ``resend_s`` until one is
    answered; ``resend_s=None`` sends once (a ChangeState: a second one would ask for a second transition).
    """
    futures = [client.call_async(request)]
    sent = [time.monotonic()]

    def answered():
        done = next((f for f in futures if f.done()), None)
        if done is None and resend_s is not None and time.monotonic() - sent[0] > resend_s:
            futures.append(client.call_async(request))
            sent[0] = time.monotonic()
        return done

    return wait_until(answered, timeout_s, what=f"{what or client.srv_name} to answer").result()


#: The state each transition this harness asks for ends in (lifecycle_msgs' transition ids; the names are
#: the labels GetState answers with).
TRANSITION_TARGET = {1: "inactive",       # TRANSITION_CONFIGURE
                     3: "active",         # TRANSITION_ACTIVATE
                     4: "inactive",       # TRANSITION_DEACTIVATE
                     2: "unconfigured",   # TRANSITION_CLEANUP
                     5: "finalized"}      # TRANSITION_UNCONFIGURED_SHUTDOWN


def change_state(change_client, get_client, transition: int, timeout_s: float = 10.0) -> bool:
    """One lifecycle transition as nav2_lifecycle_manager asks for it: a ChangeState, then a GetState that
    must show the transition's target (``TRANSITION_TARGET``). A ChangeState whose reply is lost (see
    ``call_service``) is not sent again: the GetState alone says whether the transition happened."""
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState, GetState

    try:
        ok = call_service(change_client, ChangeState.Request(transition=Transition(id=transition)), timeout_s,
                          resend_s=None).success
    except TimeoutError:
        ok = True
    return ok and call_service(get_client, GetState.Request(), timeout_s).current_state.label == \
        TRANSITION_TARGET[transition]


class BackgroundNode:
    """This process's own node on the graph: its own rclpy context and domain, spun by a daemon thread.

    Publishers, subscriptions and timers can be created on ``.node`` at any time (the executor wakes for
    them); ``close()`` stops the spinning and shuts the context down.
    """

    def __init__(self, name: str, domain_id: int):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions

        self._rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        try:
            self.executor.spin()
        except Exception:  # noqa: BLE001 - the context is shut down under it by close()
            pass

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=2.0)
        self._thread.join(5)
        self.node.destroy_node()
        self._rclpy.try_shutdown(context=self.context)


class RosProcess:
    """A child Python process (``python -m module ...``) whose output lines are collected as they come."""

    def __init__(self, args: Sequence[str], env: dict[str, str], name: str = "", cwd: Optional[str] = None):
        self.name = name or " ".join(args[:2])
        self.lines: list[str] = []
        self._cond = threading.Condition()
        self.proc = subprocess.Popen(
            [sys.executable, *args], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env,
            start_new_session=True, cwd=cwd,
        )
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            with self._cond:
                self.lines.append(line.rstrip("\n"))
                self._cond.notify_all()
        with self._cond:
            self._cond.notify_all()

    def wait_for_line(self, predicate: Callable[[str], bool], timeout_s: float, start: int = 0) -> str:
        deadline = time.monotonic() + timeout_s
        with self._cond:
            i = start
            while True:
                while i < len(self.lines):
                    if predicate(self.lines[i]):
                        return self.lines[i]
                    i += 1
                left = deadline - time.monotonic()
                if left <= 0 or (self.proc.poll() is not None and not self._reader.is_alive()):
                    raise TimeoutError(f"{self.name}: no matching line in {timeout_s} s; output:\n" + self.output())
                self._cond.wait(min(left, 0.1))

    def output(self, last: int = 60) -> str:
        return "\n".join(self.lines[-last:])

    def stop(self, sig: int = signal.SIGINT, timeout_s: float = 10.0) -> Optional[int]:
        if self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, sig)
            except ProcessLookupError:
                pass
            try:
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(5)
        self._reader.join(2)
        return self.proc.returncode


class ParamClient:
    """``ros2 param get/set/describe`` against one node (``name`` or ``ns/name``), from a node of its own."""

    def __init__(self, domain: int, node_name: str) -> None:
        from rcl_interfaces.srv import DescribeParameters, GetParameters, SetParameters

        self.bg = BackgroundNode("param_test_client", domain)
        self._get = self.bg.node.create_client(GetParameters, f"/{node_name}/get_parameters")
        self._set = self.bg.node.create_client(SetParameters, f"/{node_name}/set_parameters")
        self._describe = self.bg.node.create_client(DescribeParameters, f"/{node_name}/describe_parameters")
        for c in (self._get, self._set, self._describe):
            wait_until(lambda c=c: c.service_is_ready(), 30.0, interval_s=0.05, what=f"{c.srv_name} ready")

    def _call(self, client, request):
        return call_service(client, request)

    def get(self, *names: str) -> list:
        from rclpy.parameter import parameter_value_to_python

        res = self._call(self._get, self._get.srv_type.Request(names=list(names)))
        return [parameter_value_to_python(v) for v in res.values]

    def set(self, **values) -> list:
        """``set(**{"a.b": 1})``: one SetParameters call; the result of each, in order."""
        from rclpy.parameter import Parameter

        params = [Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]
        return list(self._call(self._set, self._set.srv_type.Request(parameters=params)).results)

    def describe(self, *names: str) -> list:
        return list(self._call(self._describe, self._describe.srv_type.Request(names=list(names))).descriptors)

    def close(self) -> None:
        self.bg.close()
