"""Rendered frames for what can be rendered, the token-level model for the rest, in one frame.

The synthetic camera draws only classes it has a photo sprite for (a person, a cat, a cup); a chair or
a table would be invisible to it, and a demo that says "the static chair never fired" would be saying
nothing. So actors with a sprite go through render -> real detector -> lexical (``CameraSensor``), and
the others through ``TokenSensor`` (ground truth through the same camera geometry, with depth noise and
misses, no false positives: the detector makes its own). Both produce ``Token``s stamped at the same
capture time, in the same frames, so the tracker and everything after it see one frame. Not modelled:
occlusion between the two groups.
"""
from __future__ import annotations

from typing import Sequence

from perception.types import OdomSample, Token
from sim.sensors.camera_sensor import CameraSensor
from sim.sensors.sprites import SPRITES
from sim.sensors.token_sensor import TokenSensor
from sim.world.actors import ActorState
from sim.world.world import RobotTruth


class MixedSensor:
    """``observe(truth, odom, actors, stamp_s)``: camera tokens for sprite classes + model tokens for the rest."""

    def __init__(self, camera: CameraSensor, model: TokenSensor) -> None:
        self.camera, self.model = camera, model
        #: Classes that reached the tracker through the token-level model rather than the detector.
        self.modelled: set[str] = set()

    def observe(self, truth: RobotTruth, odom: OdomSample, actors: Sequence[ActorState],
                stamp_s: float) -> tuple[Token, ...]:
        drawn = [a for a in actors if a.class_name in SPRITES]
        rest = [a for a in actors if a.class_name not in SPRITES]
        self.modelled.update(a.class_name for a in rest)
        tokens = self.camera.observe(truth, odom, drawn, stamp_s)
        return tokens + (self.model.observe(truth, odom, rest, stamp_s) if rest else ())
