"""The supervisor ROS 2 node (SPEC 4, 5): a thin adapter between the DDS graph and ``SupervisorService``.

In: the tracks topic (``/deepspatial/tracks``, std_msgs/String JSON as written by the perception node and
read by ``perception.codec.decode_frame``) — or, in one process with perception, frames handed straight to
``on_frame`` by ``FrameTap`` — odometry (``/odom``, best effort so any publisher matches) and the
navigation stack's commands (``cmd_vel_smoothed``; Twist, or TwistStamped when ``ros.cmd_in_stamped``).
Out: the gated ``cmd_vel`` (TwistStamped when ``ros.cmd_out_stamped``: the input's header when the input is
stamped, else the node clock's stamp and ``ros.base_frame_id``),
``/deepspatial/state`` (String JSON, transient-local, on each state change), ``/deepspatial/collision_alert``
(String JSON, when a predicted-collision episode opens) and ``/diagnostics``.

Time is the node's clock (ROS time): every stamp comparison, timeout and the watchdog timer run on it, so
under ``use_sim_time`` they follow ``/clock`` (rosgraph_msgs/Clock); a clock that steps back faults until the
inputs are fresh on the new timeline (``SupervisorService.clock_went_back``).

Gating is event-driven: each command is answered in its own callback with the current decision, so the
gate adds one lock and one comparison per component to the DDS hop. The watchdog timer
(``supervisor.watchdog_hz``) publishes zero while commands are older than ``cmd_timeout_s`` or the machine
is in fault (perception or odometry older than their timeouts, or stamped ahead of this clock), for
``supervisor.stop_pub_timeout_s`` after the last command, then nothing until the next one (Nav2's
collision-monitor behaviour: another velocity source can drive the base while navigation is idle). The
diagnostics status is named by the node's fully qualified name (``/robot1/deepspatial_supervisor``). Commands and the watchdog share one
mutually exclusive callback group (a zero from the timer never overtakes a fresher answer); tracks and
odometry have their own group, so a multi-threaded executor never queues the gate behind them. A
malformed tracks message is counted and reported in ``/diagnostics``, never a crash: perception then
goes stale and the watchdog faults. Tracks messages are parsed on a decoder thread of their own (newest
wins), so a 50-track message never holds up a command. ``stop()`` publishes zero and waits (bounded) for it to be delivered.
Under ``deepspatial run`` with the API, ``/diagnostics`` carries ``api_running`` and ``api_restarts``: a dead
API (its process or thread) is a WARN and one error line, never a reason to stop gating (a dead API process
is started again: api/process.py).
"""
from __future__ import annotations

import dataclasses
import json
import math
import threading
import time
from typing import Callable, Optional

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Twist, TwistStamped
from nav_msgs.msg import Odometry
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.lifecycle import LifecycleNodeMixin, LifecycleState, TransitionCallbackReturn
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String

from perception import codec
from perception.types import Frame, OdomSample
from supervisor.ros import ros_clock, ros_io
from supervisor.ros.frame_ids import FrameIdCheck
from supervisor.ros.ros_clock import NodeTime
from supervisor.config import Config
from supervisor.gate import ZERO, Command
from supervisor.ros.latest import LatestSlot
from supervisor.machine import State
from supervisor.events.records import EpisodeOpen
from supervisor.core import SupervisorService

NODE_NAME = "deepspatial_supervisor"
STATE_TOPIC = "deepspatial/state"   # relative: under the node's namespace
ALERT_TOPIC = "deepspatial/collision_alert"
# Best effort matches reliable and best-effort odometry publishers alike (sensor-data compatible).
ODOM_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST)
_LEVEL = {State.FAULT: 2, State.STARTING: 1}   # diagnostic_msgs levels: 0 OK, 1 WARN, 2 ERROR
_LOG_PERIOD_S = 5.0


def alert_dict(op: EpisodeOpen) -> dict:
    """The collision-alert JSON: the episode's Table II fields at detection (no snapshot), NaN as null."""
    d = {k: v for k, v in dataclasses.asdict(op).items() if k != "snapshot"}
    d["episode"] = d.pop("key")
    return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in d.items()}


class FrameTap:
    """Wraps a FrameProcessor so every frame it produces also goes to ``sink`` (perception in-process), and
    every colour image it is given to ``on_image(stamp_s, rgb)`` (the episode recorder's frames).

    Everything else (``on_odom``, ``check_stamp``, ``last_drop`` ...) is the processor's own.
    """

    def __init__(self, processor, sink: Callable[[Frame], None],
                 on_image: Optional[Callable[[float, object], None]] = None) -> None:
        self._processor = processor
        self._sink = sink
        self._on_image = on_image

    def process(self, rgb, depth, intrinsics, stamp_s, *args, **kwargs) -> Optional[Frame]:
        frame = self._processor.process(rgb, depth, intrinsics, stamp_s, *args, **kwargs)
        if self._on_image is not None:
            self._on_image(stamp_s, rgb)
        if frame is not None:
            self._sink(frame)
        return frame

    def __getattr__(self, name):
        return getattr(self._processor, name)


class _Counts:
    """Problems with inputs: counted for diagnostics, logged at most once per kind every few seconds."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.malformed_tracks = 0
        self.bad_odometry = 0
        self.last_problem = ""
        self.since_report = 0
        self._logged_s: dict[str, float] = {}

    def problem(self, kind: str, text: str, now_s: float) -> bool:
        """Count one; True when it should be logged now."""
        with self.lock:
            if kind == "malformed_tracks":
                self.malformed_tracks += 1
            else:
                self.bad_odometry += 1
            self.last_problem = f"{kind}: {text}"
            self.since_report += 1
            if now_s - self._logged_s.get(kind, -math.inf) < _LOG_PERIOD_S:
                return False
            self._logged_s[kind] = now_s
            return True


class SupervisorNode(Node):
    """Subscriptions and publishers around one ``SupervisorService`` (see the module docstring)."""

    #: A plain node gates from the start; a managed one only while active.
    STARTS_GATING = True

    def __init__(self, cfg: Config, service: SupervisorService, *, subscribe_tracks: bool = True,
                 node_time: Optional[NodeTime] = None, **node_kwargs) -> None:
        super().__init__(NODE_NAME, **node_kwargs)
        self.cfg = cfg
        self.service = service
        self.gating = self.STARTS_GATING   # off: no command is answered, no input is fed to the service
        # the node's clock (ROS time: /clock under use_sim_time), the service's timebase too when it was
        # built with ``node_time``: message stamps, ages and the watchdog all compare on it
        clock = self.get_clock()
        self._now = lambda: ros_clock.seconds(clock)
        if node_time is not None:
            node_time.bind(clock)
        self._jump_handle = ros_clock.on_jump_back(self, self._on_clock_back)
        self._in_stamped, self._out_stamped = cfg.ros.cmd_in_stamped, cfg.ros.cmd_out_stamped
        self._in_type = TwistStamped if self._in_stamped else Twist
        self._msg_type = TwistStamped if self._out_stamped else Twist
        self._base_frame_id = cfg.ros.base_frame_id
        self._frame_id = self._base_frame_id   # a stamped zero of the watchdog: the last input's frame
        self.frame_ids = FrameIdCheck()
        self._last_state: Optional[State] = None
        self._state_lock = threading.Lock()
        self.counts = _Counts()
        self.stopped = False
        # set by `deepspatial run` when it serves the API (an ApiProcess or ApiServer: ``running``,
        # ``restarts``): the API dying must not stop the gate, but it must not go unnoticed either
        # (diagnostics WARN + a log line)
        self.api = None
        self._api_was_running = True
        r = cfg.ros
        gate_group, input_group, report_group = (MutuallyExclusiveCallbackGroup() for _ in range(3))
        self._cmd_pub = self.create_publisher(self._msg_type, r.cmd_out_topic, ros_io.COMMAND_QOS)
        self._state_pub = self.create_publisher(String, STATE_TOPIC, ros_io.STATE_QOS)
        self._alert_pub = self.create_publisher(String, ALERT_TOPIC, ros_io.DATA_QOS)
        self._diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", ros_io.DATA_QOS)
        service.add_episode_listener(self._publish_alert)
        self.create_subscription(self._in_type, r.cmd_in_topic, self._on_command, ros_io.COMMAND_QOS,
                                 callback_group=gate_group)
        self.create_timer(1.0 / cfg.supervisor.watchdog_hz, self._on_watchdog, callback_group=gate_group)
        self.create_subscription(Odometry, r.odom_topic, self._on_odom, ODOM_QOS, callback_group=input_group)
        self._tracks_in: LatestSlot[str] = LatestSlot()
        self._decoder: Optional[threading.Thread] = None
        if subscribe_tracks:
            self.create_subscription(String, r.tracks_topic, self._on_tracks, ros_io.DATA_QOS,
                                     callback_group=input_group)
            self._decoder = threading.Thread(target=self._decode_tracks, name="tracks-decoder", daemon=True)
            self._decoder.start()
        self.create_timer(r.diagnostics_period_s, self._publish_diagnostics, callback_group=report_group)
        self._publish_state()

    # --- the gate ---------------------------------------------------------------------------------------

    def _on_command(self, msg) -> None:
        if not self.gating:
            return
        now = self._now()
        twist = msg.twist if self._in_stamped else msg
        out = self.service.on_command(Command.from_tuple(ros_io.twist_to_tuple(twist)), now)
        self._publish_command(out, msg.header if self._in_stamped else None)
        if self.service.state is not self._last_state:
            self._publish_state()

    def _on_watchdog(self) -> None:
        if self.stopped or not self.gating:
            return
        out = self.service.tick(self._now())
        if out is not None:
            self._publish_command(out)
        if self.service.state is not self._last_state:
            self._publish_state()

    def _publish_command(self, cmd: Command, header=None) -> None:
        msg = self._msg_type()
        if self._out_stamped:
            if header is not None:
                msg.header = header
                self._frame_id = header.frame_id
            else:
                ros_io.s_to_stamp(self._now(), msg.header.stamp)
                msg.header.frame_id = self._frame_id
            ros_io.tuple_to_twist(cmd.as_tuple(), msg.twist)
        else:
            ros_io.tuple_to_twist(cmd.as_tuple(), msg)
        self._cmd_pub.publish(msg)

    # --- inputs -----------------------------------------------------------------------------------------

    def _on_tracks(self, msg: String) -> None:
        # Parsing 50 tracks costs ~4 ms of Python: done on the decoder thread, never in the executor that
        # answers commands. A message the decoder had no time for is superseded and counted as dropped.
        if not self.gating:
            return
        if self._tracks_in.put(msg.data) is not None:
            self.service.note_dropped_frames(1)

    def _decode_tracks(self) -> None:
        while not self._tracks_in.closed:
            data = self._tracks_in.take(0.5)
            if data is not None:
                self.decode_tracks(data)

    def decode_tracks(self, data: str) -> None:
        """One tracks message (JSON text): decoded and handed on, or counted as malformed."""
        try:
            frame = codec.decode_frame(json.loads(data))
            if frame.robot is None:
                raise ValueError("no robot state in the tracks message")
        except (ValueError, TypeError, RecursionError) as err:  # json's errors are ValueErrors
            self._problem("malformed_tracks", f"{type(err).__name__}: {err}")
            return
        self.on_frame(frame)

    def on_frame(self, frame: Frame) -> None:
        """One perception cycle (from the tracks topic, or from the perception worker via FrameTap)."""
        if not self.gating:
            return
        if frame.robot is None:
            self._problem("malformed_tracks", "a frame without a robot state")
            return
        self.service.on_frame(frame.tracks, frame.forecasts, frame.robot, frame.stamp_s, frame.timings_ms, frame.view)
        if self.service.state is not self._last_state:
            self._publish_state()

    def _on_odom(self, msg: Odometry) -> None:
        if not self.gating:
            return
        try:
            self.service.on_odom(OdomSample(*ros_io.odometry_to_tuple(msg)))
        except ros_io.MessageError as err:
            self._problem("bad_odometry", str(err))
            return
        warning = self.frame_ids.check("odometry", msg.child_frame_id, self._base_frame_id, "ros.base_frame_id")
        if warning:
            self.get_logger().warning(f"{warning}: its twist is taken as the base's")

    def _on_clock_back(self, reason: str) -> None:
        self.get_logger().warning(f"{reason}: inputs forgotten, fault until they are fresh again")
        self.service.clock_went_back(reason)
        self._publish_command(ZERO)
        self._publish_state()

    def _problem(self, kind: str, text: str) -> None:
        if self.counts.problem(kind, text[:300], time.monotonic()):
            self.get_logger().warning(f"{kind} ({self.counts.malformed_tracks} tracks, "
                                      f"{self.counts.bad_odometry} odometry so far): {text[:300]}")

    # --- reports ----------------------------------------------------------------------------------------

    def _publish_state(self) -> None:
        with self._state_lock:
            st = self.service.status()
            state = State(st.state)
            if state is self._last_state:
                return
            self._last_state = state
            last = st.last_transition or {}
            body = {"state": st.state, "since_s": st.state_since_s, "latched": st.latched,
                    "decision": st.decision.as_dict(), "reason": st.last_reason, "from": last.get("from"),
                    "inputs_fresh": st.inputs_fresh, "policy": st.policy}
            self._state_pub.publish(String(data=json.dumps(body)))

    def _publish_alert(self, op: EpisodeOpen) -> None:
        self._alert_pub.publish(String(data=json.dumps(alert_dict(op))))

    def _publish_diagnostics(self) -> None:
        st = self.service.status()
        c = self.counts
        with c.lock:
            recent, c.since_report = c.since_report, 0
            malformed, bad_odom, last_problem = c.malformed_tracks, c.bad_odometry, c.last_problem
        state = State(st.state)
        level = _LEVEL.get(state, 1 if recent else 0)
        reason = st.last_reason
        message = f"{state.value}: {reason}" if reason else state.value
        if recent:
            message += f"; {recent} bad input messages since the last report ({last_problem})"
        if not st.events.get("writable", True):  # gating goes on, but nothing is on record: an ERROR
            level = 2
            message += f"; the event log is not writable ({st.events.get('last_error')})"
        for key, name in (("camera", "perception"), ("odom", "odometry")):
            ahead = st.inputs[key].ahead_s
            if ahead is not None and name + " stamped" not in message:
                message += f"; {name} stamped {ahead:.1f} s ahead of this clock"
        api_up = None if self.api is None else bool(self.api.running)
        api = [] if api_up is None else [("api_running", str(api_up)), ("api_restarts", str(self.api.restarts))]
        if api_up is False:
            level = max(level, 1)
            message += "; the REST API is not running (gating goes on)"
            if self._api_was_running:
                self.get_logger().error("the REST API has stopped; gating goes on without it")
        self._api_was_running = api_up is not False
        inputs = st.inputs

        def fmt(v) -> str:
            return "none" if v is None else (f"{v:.3f}" if isinstance(v, float) else str(v))

        values = [("state", state.value), ("policy", st.policy), ("decision", st.decision.action.value),
                  ("decision_reason", st.decision.reason), ("latched", str(st.latched)),
                  *((f"{k}_age_s", fmt(v.age_s)) for k, v in inputs.items()),
                  *((f"{k}_rate_hz", fmt(v.rate_hz)) for k, v in inputs.items()),
                  ("malformed_tracks", str(malformed)), ("bad_odometry", str(bad_odom)),
                  ("last_problem", last_problem), ("frame_id_warning", self.frame_ids.last_warning),
                  ("dropped_frames", str(st.dropped_frames)),
                  ("invalid_commands", str(st.invalid_commands)), ("open_episodes", str(st.open_episodes)),
                  *((f"events_{k}", fmt(v)) for k, v in st.events.items()),
                  *((f"recording_{k}", fmt(v)) for k, v in st.recordings.items()), *api, *self._extra_values()]
        msg = DiagnosticArray(status=[DiagnosticStatus(
            level=bytes([level]), name=self.get_fully_qualified_name(), message=message,
            hardware_id=self.cfg.ros.cmd_out_topic,
            values=[KeyValue(key=k, value=v) for k, v in values])])
        msg.header.stamp = self.get_clock().now().to_msg()
        self._diag_pub.publish(msg)

    def _extra_values(self) -> list[tuple[str, str]]:
        return []

    # --- shutdown ---------------------------------------------------------------------------------------

    def destroy_node(self) -> None:
        self._close_decoder()
        super().destroy_node()

    def _close_decoder(self) -> None:
        self._tracks_in.close()
        if self._decoder is not None and self._decoder is not threading.current_thread():
            self._decoder.join(2.0)

    def stop(self, timeout_s: float = 1.0) -> None:
        """Publish zero and wait up to ``timeout_s`` for subscribers to acknowledge it (call after the
        executor stopped, before destroying the node)."""
        self.stopped = True
        self._close_decoder()  # no frame decided after the last zero
        self._publish_command(ZERO)
        try:
            self._cmd_pub.wait_for_all_acked(timeout_sec=timeout_s)
        except Exception:  # noqa: BLE001 - best effort: the zero was published
            pass


class ManagedSupervisorNode(LifecycleNodeMixin, SupervisorNode):
    """The supervisor as a managed node (``rclpy.lifecycle``), brought up by ``nav2_lifecycle_manager`` through
    the standard ``lifecycle_msgs`` services (``deepspatial run --managed``).

    Unconfigured and inactive publish one zero on ``cmd_vel`` and then nothing (commands are not answered,
    inputs are not fed); active gates as the plain node does, from a fault that clears once perception and
    odometry are fresh (stamps from before the pause are no evidence). Deactivate, cleanup and shutdown close
    the open collision episodes and put the transition on record (``lifecycle`` rows); an error in a
    transition goes through ErrorProcessing, which publishes zero and returns to unconfigured. The event log
    and the parameters live as long as the process (set at start, ``--params-file``).
    """

    STARTS_GATING = False

    def __init__(self, cfg: Config, service: SupervisorService, *, on_finalized: Callable[[], None] = lambda: None,
                 **kwargs) -> None:
        SupervisorNode.__init__(self, cfg, service, **kwargs)
        LifecycleNodeMixin.__init__(self, enable_communication_interface=True)
        self._on_finalized = on_finalized
        self._publish_command(ZERO)   # unconfigured: one zero, then nothing

    def _gate_off(self, reason: str) -> TransitionCallbackReturn:
        """Zero out, close the episodes, log the transition; an ERROR (-> ErrorProcessing) when the event log
        could not commit it: a transition the log does not show is not a consistent one."""
        self.gating = False
        self._publish_command(ZERO)
        if not self.service.pause(reason):
            self.get_logger().error(f"lifecycle: {reason}, but the event log did not commit it")
            return TransitionCallbackReturn.ERROR
        self.get_logger().info(f"lifecycle: {reason}; cmd_vel held at zero")
        return TransitionCallbackReturn.SUCCESS

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        return self._gate_off("configured (inactive)")

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.service.resume("activated")
        self.gating = True
        self._publish_state()
        self.get_logger().info("lifecycle: activated; gating cmd_vel once inputs are fresh")
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        return self._gate_off("deactivated")

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        return self._gate_off("cleaned up (unconfigured)")

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._gate_off(f"shut down from {state.label}")   # finalized even when the log is gone
        self._on_finalized()
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.gating = False
        self._publish_command(ZERO)
        self.get_logger().error(f"lifecycle: error in a transition from {state.label}; cmd_vel held at zero")
        self.service.pause(f"error in a transition from {state.label}: back to unconfigured")
        return TransitionCallbackReturn.SUCCESS

    def _extra_values(self) -> list[tuple[str, str]]:
        return [("lifecycle", self._state_machine.current_state[1])]
