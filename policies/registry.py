"""Policies by kind: the one place that knows them all, and the ``policy`` section of the config.

Every swappable part of the house has a registry of this one shape: a module-level dict from kind to
factory beside the part's ``Protocol`` (``perception.tracking.TRACKERS``, ``perception.prediction.PREDICTORS``,
``perception.decoders.DECODERS``, ``POLICIES`` here), and the config's allowed kinds are that dict's keys.
A factory takes the whole section and reads its own kind's settings (``policy.paper``, ``policy.ttc``...).
"""
from __future__ import annotations

from typing import Callable, Literal, Optional

from pydantic import Field

from perception.params import Params, make_kind
from policies.base import Policy
from policies.paper import PaperPolicy, PaperRuleParams
from policies.stop_circle import NoPolicy, StopCircleParams, StopCirclePolicy
from policies.ttc import TtcParams, TtcPolicy

#: kind -> factory(the ``PolicyParams``, *, threshold_m: the collision threshold in metres)
POLICIES: dict[str, Callable[..., Policy]] = {
    "paper": lambda p, *, threshold_m: PaperPolicy(p.paper, threshold_m),
    "ttc": lambda p, *, threshold_m: TtcPolicy(p.ttc, threshold_m),
    "stop_circle": lambda p, *, threshold_m: StopCirclePolicy(p.stop_circle),
    "none": lambda p, *, threshold_m: NoPolicy(),
}


class PolicyParams(Params):
    """The ``policy`` section: which policy decides, and each policy's own parameters (``none`` has none)."""

    kind: Literal[tuple(POLICIES)] = "paper"  # type: ignore[valid-type]  # the registry's names
    paper: PaperRuleParams = Field(default_factory=PaperRuleParams)
    stop_circle: StopCircleParams = Field(default_factory=StopCircleParams)
    ttc: TtcParams = Field(default_factory=TtcParams)


def make_policy(kind: Optional[str] = None, params: Optional[PolicyParams] = None, *,
                threshold_m: float) -> Policy:
    """The policy ``kind`` (default: ``params.kind``) with ``params``' settings (default: the defaults);
    ``threshold_m`` is the collision threshold (metres) for an object without a forecast."""
    params = params if params is not None else PolicyParams()
    return make_kind(POLICIES, "policy", kind or params.kind, params, threshold_m=threshold_m)
