"""The recorder process's side of ``supervisor.recording.process.RecorderProcess``: frames in, MCAP out.

``python -m supervisor.ros.recorder_node FD`` is started by the gate's process with one socket. It runs an
rclpy node of its own (``deepspatial_recorder``) that subscribes every camera's colour topic, an
``EpisodeRecorder`` whose window holds those frames (each with its camera's name) and the navigation samples
the parent sends for each recording, and the recorder's writer thread (JPEG, CDR, MCAP, the quota). Its clock
is the end of the last recording the parent released (``WRITE``), so a recording is written only once the
parent's samples for it are all in. It exits when the parent says stop or the socket closes, so it never
outlives the supervisor.
"""
from __future__ import annotations

import math
import os
import sys
import threading
from multiprocessing.connection import Connection

from supervisor.process_tuning import lower_priority
from supervisor.recording.process import HEALTH_PERIOD_S, Down, Up


class _Frames:
    """Every camera's colour images -> the recorder, converted only when its rate wants one. They arrive
    serialized: the stamp is read in place, so an image the rate skips (most of them: 30 Hz cameras,
    ``recording.frame_hz`` of 2-10) is never built into a Python message, which copies its pixels."""

    def __init__(self, node, recorder, cameras: dict[str, str]) -> None:
        from sensor_msgs.msg import Image

        from supervisor.ros import ros_io

        self.recorder = recorder
        self.received = 0
        self.bad = 0
        self._ros_io = ros_io
        self._subs = [node.create_subscription(Image, topic, self._callback(name), ros_io.SENSOR_QOS, raw=True)
                      for name, topic in cameras.items()]

    def _callback(self, camera: str):
        def on_image(raw: bytes) -> None:
            self.received += 1
            try:
                image = self._ros_io.image_from_cdr(raw)
                if not math.isfinite(image.stamp_s) or not self.recorder.wants_frame(camera, image.stamp_s):
                    return
                rgb = self._ros_io.color_to_numpy(image)
            except self._ros_io.MessageError:
                self.bad += 1
                return
            self.recorder.add_frame(image.stamp_s, rgb, camera)
        return on_image


class _Orders:
    """The parent's orders applied to the recorder: samples wait until a WRITE releases them up to its end."""

    def __init__(self, recorder, window) -> None:
        self.recorder = recorder
        self.window = window
        self.released = -math.inf   # the recorder's clock: see the module docstring
        self._pending: list = []

    def apply(self, kind: Down, value) -> None:
        if kind == Down.OPEN:
            self.recorder.episode_opened(*value)
        elif kind == Down.SAMPLES:
            self._pending.extend(value)
        elif kind == Down.WRITE:
            opened_s, key, end_s = value
            if not self.recorder.has_plan(opened_s, key):  # opened before this child was up
                self.recorder.episode_opened(opened_s, key)
            self.window.add_samples(self._pending)
            self._pending = []
            self.released = max(self.released, end_s + 1e-6)
            self.recorder.poll()
        elif kind == Down.CONFIGURE:
            self.recorder.configure(value)


def _follow(conn: Connection, orders: _Orders, frames: _Frames) -> None:
    """Apply the parent's orders until STOP or its end of the socket closes; health between orders."""
    while True:
        try:
            if not conn.poll(HEALTH_PERIOD_S):
                conn.send((Up.HEALTH, {**orders.recorder.health(), "frames_received": frames.received,
                                       "bad_images": frames.bad}))
                continue
            kind, value = conn.recv()
        except (EOFError, OSError):
            return  # the parent is gone
        if kind == Down.STOP:
            return
        orders.apply(kind, value)


def serve(conn: Connection) -> int:
    """Run until STOP or the parent's end of the socket closes (see the module docstring)."""
    kind, init = conn.recv()
    if kind != Down.INIT:
        return 2
    lower_priority(init["cfg"].nice, idle=init["cfg"].idle_priority)  # before the threads it starts
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

    from supervisor.recording.recorder import EpisodeRecorder
    from supervisor.recording.window import NavigationWindow

    window = NavigationWindow(snapshot_s=1.0)
    orders = _Orders(None, window)
    recorder = EpisodeRecorder(init["cfg"], init["dir"], window, ros=init["ros"], clock=lambda: orders.released,
                               cameras=init["cameras"])
    orders.recorder = recorder
    try:
        rclpy.init(args=["deepspatial_recorder", "--ros-args", *init["ros_args"]])
        node = rclpy.create_node("deepspatial_recorder")
        frames = _Frames(node, recorder, init["cameras"])
        recorder.start()
    except Exception as err:  # noqa: BLE001 - told to the parent, which retries
        conn.send((Up.ERROR, f"{type(err).__name__}: {err}"))
        return 2
    executor = SingleThreadedExecutor()
    executor.add_node(node)

    def spin() -> None:
        try:
            executor.spin()
        except ExternalShutdownException:
            pass

    threading.Thread(target=spin, name="recorder-executor", daemon=True).start()
    conn.send((Up.READY, os.getpid()))
    try:
        _follow(conn, orders, frames)
    finally:
        recorder.close()
        executor.shutdown(timeout_sec=2.0)
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def main(argv: list[str]) -> int:
    return serve(Connection(int(argv[1])))


if __name__ == "__main__":
    sys.exit(main(sys.argv))
