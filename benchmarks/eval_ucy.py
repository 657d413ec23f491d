"""SPEC 9.1 on the UCY development set: every method, oracle and tracker association, as markdown tables.

    python -m benchmarks.eval_ucy [--data DIR] [--config FILE] [--json OUT]

DIR defaults to $DEEPSPATIAL_UCY_DIR. Prints the per-file tables, the four-file means and the issue's
acceptance checks (default vs cv; tracker within 5 % of oracle), and exits 1 when a check fails. The
left-out figures are eval_loso.py's.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

from benchmarks.acceptance import report
from perception.evaluation import evaluate_file
from supervisor.config import load
from supervisor.perception_factory import pipeline_params

FILES = {"zara01": "crowds_zara01.txt", "zara02": "crowds_zara02.txt",
         "students001": "students001.txt", "students003": "students003.txt"}
ORACLE_METHODS = ["cv", "ca", "paper", "kalman_cv", "damped", "default"]
TRACKER_FILES = ["zara01", "zara02"]
TRACKER_METHODS = ["paper", "default"]
H = ("1", "3", "5")


def _row(name: str, r: dict, extra: str = "") -> str:
    errs = " | ".join(f"{r['horizons'][h]['mean_m']:.3f} / {r['horizons'][h]['median_m']:.3f}" for h in H)
    return f"| {name} | {r['samples']} | {errs} |{extra}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=os.environ.get("DEEPSPATIAL_UCY_DIR"))
    ap.add_argument("--config", default=None)
    ap.add_argument("--json", default=None, help="also write every result here")
    args = ap.parse_args(argv)
    if not args.data:
        print("eval_ucy: no data: pass --data or set DEEPSPATIAL_UCY_DIR", file=sys.stderr)
        return 2
    params = pipeline_params(load(args.config))
    results: dict = {"oracle": {}, "tracker": {}}
    timing: dict = {}

    print("## Oracle association (mean / median error in m at 1, 3, 5 s)\n")
    for scene, fname in FILES.items():
        print(f"### {scene}\n\n| method | samples | 1 s | 3 s | 5 s |\n|---|---|---|---|---|")
        for m in ORACLE_METHODS:
            t0 = time.perf_counter()
            r = evaluate_file(Path(args.data) / fname, 25.0, method=m, config=params)
            timing[m] = timing.get(m, 0.0) + time.perf_counter() - t0
            results["oracle"].setdefault(m, {})[scene] = r
            print(_row(m, r))
        print()

    means = {m: {h: float(np.mean([results["oracle"][m][s]["horizons"][h]["mean_m"] for s in FILES])) for h in H}
             for m in ORACLE_METHODS}
    print("### Mean over the four files (mean error, m)\n\n| method | 1 s | 3 s | 5 s | ratio to cv (1 / 3 / 5 s) |"
          "\n|---|---|---|---|---|")
    for m in ORACLE_METHODS:
        ratio = " / ".join(f"{means[m][h] / means['cv'][h]:.3f}" for h in H)
        print(f"| {m} | " + " | ".join(f"{means[m][h]:.3f}" for h in H) + f" | {ratio} |")
    print("\nTotal time per method over the four files: "
          + ", ".join(f"{m} {timing[m]:.1f} s" for m in ORACLE_METHODS) + "\n")

    print("## Tracker association (all tokens of a frame into one tracker)\n")
    print("| scene | method | samples | scored | missed | id switches | 1 s | 3 s | 5 s | 3 s vs oracle |"
          "\n|---|---|---|---|---|---|---|---|---|---|")
    checks = []
    for scene in TRACKER_FILES:
        for m in TRACKER_METHODS:
            r = evaluate_file(Path(args.data) / FILES[scene], 25.0, method=m, association="tracker", config=params)
            results["tracker"].setdefault(m, {})[scene] = r
            oracle = results["oracle"][m][scene]["horizons"]
            ratio = r["horizons"]["3"]["mean_m"] / oracle["3"]["mean_m"]
            worst = max(r["horizons"][h]["mean_m"] / oracle[h]["mean_m"] for h in H)
            errs = " | ".join(f"{r['horizons'][h]['mean_m']:.3f}" for h in H)
            print(f"| {scene} | {m} | {r['samples']} | {r['scored']} | {r['missed']} | {r['id_switches']} | {errs} "
                  f"| {ratio:.3f}x |")
            if m == "default":
                checks.append((f"{scene}: tracker error within 5 % of oracle at every horizon (worst {worst:.3f}x)",
                               worst <= 1.05))

    d, c = means["default"], means["cv"]
    checks = [
        (f"default <= cv at 3 s, four-file mean ({d['3']:.3f} vs {c['3']:.3f})", d["3"] <= c["3"]),
        (f"default <= cv at 5 s, four-file mean ({d['5']:.3f} vs {c['5']:.3f})", d["5"] <= c["5"]),
        (f"default <= 1.1x cv at 1 s, four-file mean ({d['1']:.3f} vs {c['1']:.3f})", d["1"] <= 1.1 * c["1"]),
    ] + checks
    return report(checks, args.json, results)


if __name__ == "__main__":
    sys.exit(main())
