"""The synthetic RGB-D camera + a real detector + the real lexical step, as a runner sensor.

Same ``observe(truth, odom, actors, stamp_s) -> tuple[Token, ...]`` as ``TokenSensor``, but every
frame is rendered (``sim.sensors.camera``) from the camera's true pose on the robot, run through the detector
and turned into tokens by ``perception.lexical`` (odom positions through the odometry pose at the
image stamp). Slow (a detector pass per frame): for the demo and for checks of the whole chain; the
token sensor is for long benchmark runs. Actors whose class has no sprite are not rendered (listed in
``unrendered``); the camera's own field of view applies (its default is the D435 colour stream).
"""
from __future__ import annotations

import math
from typing import Callable, Optional, Sequence

import numpy as np

from perception.egomotion import CameraExtrinsic
from perception.frame_processor import FrameDetector
from perception.lexical import LexicalParams, tokens_for_frame
from perception.types import Detection, OdomSample, RobotState, Token
from sim.sensors.camera import CameraPose, RgbdFrame, SceneObject, SyntheticCamera
from sim.sensors.sprites import SPRITES
from sim.sensors.token_sensor import CameraMount
from sim.world.actors import ActorState
from sim.world.world import RobotTruth


class CameraSensor:
    """Render -> detect -> lexical, one frame per ``observe`` call."""

    def __init__(self, camera: SyntheticCamera, detector: FrameDetector, mount: CameraMount = CameraMount(),
                 lexical: LexicalParams = LexicalParams(),
                 on_image: Optional[Callable[[float, np.ndarray], None]] = None) -> None:
        """``on_image(stamp_s, rgb)`` sees every rendered colour frame (the demo's episode recorder)."""
        if mount.rpy_rad[0] != 0.0:
            raise ValueError("the synthetic camera has no roll: mount.rpy_rad[0] must be 0")
        self.camera, self.detector, self.mount, self.lexical = camera, detector, mount, lexical
        self.on_image = on_image
        self.extrinsic = CameraExtrinsic(tuple(mount.translation_m), tuple(mount.rpy_rad))
        self.unrendered: set[str] = set()
        self.last_frame: Optional[RgbdFrame] = None
        self.last_detections: list[Detection] = []

    def camera_pose(self, truth: RobotTruth) -> CameraPose:
        """The optical centre in the world: the true base pose composed with the mount."""
        tx, ty, tz = self.mount.translation_m
        c, s = math.cos(truth.yaw), math.sin(truth.yaw)
        return CameraPose(truth.x + c * tx - s * ty, truth.y + s * tx + c * ty, tz,
                          yaw_rad=truth.yaw + self.mount.rpy_rad[2], pitch_rad=self.mount.rpy_rad[1])

    def observe(self, truth: RobotTruth, odom: OdomSample, actors: Sequence[ActorState],
                stamp_s: float) -> tuple[Token, ...]:
        objects = []
        for a in actors:
            if a.class_name not in SPRITES:
                self.unrendered.add(a.class_name)
                continue
            objects.append(SceneObject(a.class_name, (a.position[0], a.position[1], a.height_m / 2.0), a.height_m))
        frame = self.camera.render(objects, self.camera_pose(truth), stamp_s)
        if self.on_image is not None:
            self.on_image(stamp_s, frame.color)
        detections = self.detector.detect(frame.color)
        self.last_frame, self.last_detections = frame, detections
        pose = RobotState(odom.x, odom.y, odom.yaw, odom.v_mps, odom.w_radps, odom.stamp_s)
        return tuple(tokens_for_frame(detections, frame.depth_mm, frame.intrinsics, stamp_s, frame.color,
                                      self.lexical, pose=pose, extrinsic=self.extrinsic, skip_invalid=True))
