"""Policies by name: the one place that knows them all, and the ``policy`` section of the config.

Every swappable part of the house has a registry of this one shape: a module-level dict from name to
factory beside the part's ``Protocol`` (``perception.tracking.TRACKERS``, ``perception.prediction.PREDICTORS``,
``perception.decoders.DECODERS``, ``POLICIES`` here), and the config's allowed names are that dict's keys.
"""
from __future__ import annotations

from typing import Callable, Literal

from pydantic import Field

from policies.base import Policy
from policies.paper import PaperPolicy, PaperRuleParams
from policies.stop_circle import NoPolicy, StopCircleParams, StopCirclePolicy
from policies.ttc import TtcParams, TtcPolicy

#: name -> factory(policy params, collision threshold in metres)
POLICIES: dict[str, Callable[["PolicyParams", float], Policy]] = {
    "paper": lambda p, threshold_m: PaperPolicy(p, threshold_m),
    "ttc": lambda p, threshold_m: TtcPolicy(p.ttc, threshold_m),
    "stop_circle": lambda p, threshold_m: StopCirclePolicy(p),
    "none": lambda p, threshold_m: NoPolicy(),
}


class PolicyParams(PaperRuleParams, StopCircleParams):
    """The ``policy`` section: which policy decides, and every policy's own parameters."""

    name: Literal[tuple(POLICIES)] = "paper"  # type: ignore[valid-type]  # the registry's names
    ttc: TtcParams = Field(default_factory=TtcParams)


def make_policy(params: PolicyParams, threshold_m: float) -> Policy:
    """The policy ``params.name`` with its parameters; ``threshold_m`` is the collision threshold (metres)."""
    return POLICIES[params.name](params, threshold_m)
