"""The benchmark's policies and their one display name each: read by the suite (what to run) and the report
(what to call it), so neither imports the other."""
from __future__ import annotations

from typing import Optional

#: The benchmark's policies, in report order: key -> (display name, config patch; None = no supervisor). The
#: display name is the policy's one name in every table, the figure, bench.json's ``policies`` and the README.
POLICIES: dict[str, tuple[str, Optional[dict]]] = {
    "none": ("no supervisor", None),
    "stop_circle": ("stop circle", {"policy": {"kind": "stop_circle"}}),
    # the papers' method only: their tracker, predictor and rules (every horizon for every object), no closest
    # approach, 0.5 m for everyone
    "paper": ("paper", {"tracker": {"kind": "paper"}, "prediction": {"kind": "paper"},
                        "policy": {"kind": "paper", "paper": {"closest_approach": False, "still_horizon_s": 5.0}},
                        "collision": {"alive_threshold_m": 0.5, "class_thresholds_m": {}},
                        "supervisor": {"trigger_min_s": 0.0}}),   # the papers stop at once
    # the papers' tracker + rules plus our closest-approach check, 0.7 m alive margin and a still object's 3 s reach
    "paper_hybrid": ("paper hybrid",
                     {"tracker": {"kind": "paper"}, "prediction": {"kind": "paper"}, "policy": {"kind": "paper"}}),
    "default": ("default", {}),
}
#: Every name a bench row can have: the policies and the sweep's tuned circle.
DISPLAY_NAMES: dict[str, str] = {key: name for key, (name, _) in POLICIES.items()} | {
    "stop_circle_tuned": "tuned circle"}
