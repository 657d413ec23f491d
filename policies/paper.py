"""The default policy: DeepSpatial's application rules (SPEC 3.5, paper section IV).

1. A collision predicted now (0 s), at any horizon (1, 3, 5 s; a still object's up to 3 s, see below) or
   at the closest point of approach -> STOP, naming the track and the earliest colliding horizon. (The
   paper's "save the navigation data" is the supervisor's job: it logs the episode with a navigation
   snapshot.) The closest-approach check is ours (``closest_approach``; off = the paper's horizons only).
2. Every object in motion (ground speed >= ``moving_speed_mps``) is not moving towards the robot (its
   velocity relative to the robot has no positive component along object -> robot) and is farther than
   ``clear_distance_m`` -> CONTINUE (no unnecessary stop).

Precedence of rule 2 over rule 1 *now*: the paper's rule 2 says such an object lets the robot continue
"to avoid an unnecessary stop". Our alive margin (``collision.alive_threshold_m``, 0.7 m) is wider than
the rule's 0.5 m, so a person 0.6 m away walking off at 1 m/s would be a collision "now" under rule 1
and a continue under rule 2; the paper cannot have both, because its threshold and its rule-2 distance
are the same 0.5 m. We read it as the paper does: for an object that rule 2 clears, the 0 s distance
check does not apply. Its *predicted* collisions still stop (a robot turning into it, say): rule 2 speaks
of where the object is going now, rule 1 of where both will be.
3. Anything else keeps the current decision: an object approaching without a predicted collision, or any
   object within ``clear_distance_m``, neither starts nor releases a stop.

State: the last decision (initially CONTINUE), so rule 3 can keep it; ``reset()`` forgets it.

Ours: a still object (slower than ``moving_speed_mps``) counts up to ``still_horizon_s`` (3 s) ahead, its
horizons and its closest approach alike; 5 s keeps the papers' rule. Such an object closes only as fast as
the robot drives, so what it would meet at 5 s the 3 s horizon meets two seconds later, while the robot needs
well under that to stop (0.6 s from 0.5 m/s at 0.8 m/s^2). A walker's new track has no speed for its first
frames and counts as still meanwhile; its 3 s forecast still reaches past the camera's 6 m at 2 m/s closing.
What it spares: the stop-hold-creep cycle past a bystander standing beside a turn, whose 5 s arc passes
within the margin.

Deliberate reading where the paper is silent: a static object (below ``moving_speed_mps``) farther than
``clear_distance_m`` with no predicted collision does not hold a stop, and an empty scene is clear.
Otherwise a chair in view, or a person who left the view, would keep the robot stopped forever.
(Static objects in the robot's path still stop it through rule 1: the predictor moves the robot.)
"""
from __future__ import annotations

from typing import Optional, Sequence

from pydantic import Field

from perception.params import Params
from perception.types import Forecast, RobotState, Track
from policies.base import Candidate, Decision, closing_speed_mps, distance_now_m, predicted_collisions


class PaperRuleParams(Params):
    """Rule 2's two numbers (what counts as moving, the distance beyond which an object may clear), whether
    rule 1 also checks the closest point of approach, and how far ahead a still object's collision counts."""

    moving_speed_mps: float = Field(0.1, ge=0.0, le=10.0)
    clear_distance_m: float = Field(0.5, ge=0.0, le=20.0)
    closest_approach: bool = True  # rule 1 also at the closest point of approach (ours; False = the paper's)
    still_horizon_s: float = Field(3.0, ge=0.0, le=60.0)  # a still object counts this far ahead (5 s = the papers')


class PaperPolicy:
    """DeepSpatial's stop / continue rules with a one-decision memory (see the module docstring)."""

    name = "paper"

    def __init__(self, params: PaperRuleParams, threshold_m: float) -> None:
        self.moving_speed_mps = params.moving_speed_mps
        self.clear_distance_m = params.clear_distance_m
        self.closest_approach = params.closest_approach
        self.still_horizon_s = params.still_horizon_s
        #: Threshold for an object that comes without a forecast (a forecast carries its own threshold).
        self.threshold_m = threshold_m
        self._last = Decision.go("start: no decision yet")

    @property
    def last_decision(self) -> Decision:
        return self._last

    def reset(self, to: Optional[Decision] = None) -> None:
        """Forget the held decision (back to CONTINUE), or carry ``to`` over (e.g. across a config change)."""
        self._last = to if to is not None else Decision.go("reset")

    def _in_motion(self, track: Track) -> bool:
        """Rule 2's "in motion" (ground speed at least ``moving_speed_mps``); anything slower is still."""
        return track.speed_mps >= self.moving_speed_mps

    def _rule2_clears(self, track: Track, robot: RobotState) -> bool:
        """Rule 2's object: in motion, not moving towards the robot, farther than ``clear_distance_m``."""
        return (self._in_motion(track) and closing_speed_mps(track, robot) <= 0.0
                and distance_now_m(track, robot) > self.clear_distance_m)

    def candidates(self, tracks: Sequence[Track], forecasts: Sequence[Forecast],
                   robot: RobotState) -> list[Candidate]:
        """Rule 1's predicted collisions, rule 2 first: an object rule 2 clears has no 0 s candidate, and a
        still object none beyond ``still_horizon_s``."""
        hits = predicted_collisions(tracks, forecasts, robot, self.threshold_m, self.closest_approach,
                                    cleared_now=lambda track: self._rule2_clears(track, robot))
        still = {t.id for t in tracks if not self._in_motion(t)}
        return [h for h in hits if h.horizon_s <= self.still_horizon_s or h.track_id not in still]

    def decide(self, tracks: Sequence[Track], forecasts: Sequence[Forecast], robot: RobotState,
               candidates: Optional[Sequence[Candidate]] = None) -> Decision:
        # Rule 1: the earliest predicted collision over all objects wins.
        hits = self.candidates(tracks, forecasts, robot) if candidates is None else candidates
        if hits:
            first = min(hits)
            h, d = first.horizon_s, first.distance_m
            when = "now" if h == 0.0 else f"in {round(h, 2):g} s"
            self._last = Decision.stop(f"collision predicted {when}: track {first.track_id} ({first.class_name}) "
                                       f"at {d:.2f} m", first.track_id, h)
            return self._last

        # Rule 2 / 3: every object either clears (rule 2) or keeps the current decision (rule 3).
        for track in tracks:
            if distance_now_m(track, robot) <= self.clear_distance_m:
                return self._last  # too close to call: keep
            if self._in_motion(track) and closing_speed_mps(track, robot) > 0.0:
                return self._last  # approaching without a predicted collision: keep
        n = len(tracks)
        self._last = Decision.go("no objects" if n == 0 else f"clear: no collision predicted, {n} object(s) "
                                 "not approaching or out of reach")
        return self._last
