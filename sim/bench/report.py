"""The benchmark's views: markdown tables for the terminal and the README, and one PNG figure.

Pure functions of the ``sim.bench.suite.run_bench`` result; matplotlib is imported only to draw (Agg backend).
"""
from __future__ import annotations

import textwrap
from pathlib import Path
from typing import Optional

_COLUMNS = ("policy", "collisions", "min clearance (m)", "stops", "unnecessary stops", "stopped (s)",
            "median reaction, SPEC onset (s)", "median reaction, in-view onset (s)",
            "median reaction, no-return onset (s)", "no-return: pre-empted / stopped first / late / missed",
            "missed reactions",
            "route time (s)", "vs none", "unfinished runs", "logged episodes")


def _f(v, fmt: str = ".2f") -> str:
    if v is None:
        return "-"
    if isinstance(v, float) and v == float("inf"):
        return "inf"
    return format(v, fmt)


def rows(result: dict) -> list[tuple[str, dict]]:
    """(label, totals) in report order: none, circle at the config radius, the tuned circle, paper, the hybrid, default."""
    bp = result["by_policy"]
    out = [("no supervisor", bp["none"]),
           (f"stop circle r = {result['stop_circle_radius_m']:g} m", bp["stop_circle"])]
    tuned = result.get("tuned_circle")
    if tuned and tuned["totals"] is not None:
        out.append((f"stop circle tuned, r = {tuned['radius_m']:g} m", tuned["totals"]))
    out += [("papers' method only", bp["paper"])]
    if "paper_hybrid" in bp:
        out.append(("hybrid: papers' method + our closest approach and alive margin", bp["paper_hybrid"]))
    out.append(("default (kalman + adaptive)", bp["default"]))
    return out


def _line(cells) -> str:
    return "| " + " | ".join(str(c) for c in cells) + " |"


def suite_table(result: dict) -> str:
    none_route = result["by_policy"]["none"]["route_time_s"]
    lines = [_line(_COLUMNS), _line(["---"] * len(_COLUMNS))]
    for label, t in rows(result):
        events = "-" if label == "no supervisor" else t["events"]
        lines.append(_line([label, t["collisions"], _f(t["min_clearance_m"]), t["stops"], t["unnecessary_stops"],
                            _f(t["stopped_time_s"], ".1f"), _f(t["median_reaction_s"]),
                            _f(t["median_seen_reaction_s"]), _f(t["median_no_return_reaction_s"]),
                            _no_return_counts(t), t["missed_reactions"], _f(t["route_time_s"], ".1f"),
                            f"{t['route_time_s'] / none_route - 1:+.1%}", t["unfinished"], events]))
    return "\n".join(lines)


def _no_return_counts(t: dict) -> str:
    """Stops that pre-empted a point of no return / episodes that reached one with the stop already in
    effect / reached it before the stop / never got a zero output."""
    late = t["no_return_reached"] - t["no_return_stopped_first"]
    return f"{t['no_return_pre_empted']} / {t['no_return_stopped_first']} / {late} / {t['no_return_missed']}"


def scenario_table(result: dict) -> str:
    """Per scenario and policy: collisions / unnecessary stops / mean route time (s; '-' = never finished)."""
    pols = list(result["by_scenario"])
    lines = [_line(["scenario"] + [result["policies"][p] for p in pols]), _line(["---"] * (len(pols) + 1))]
    for name in result["scenarios"]:
        cells = [name]
        for p in pols:
            t = result["by_scenario"][p][name]
            route = "-" if t["unfinished"] == t["runs"] else _f(t["route_time_s"] / 1.0, ".1f")
            cells.append(f"{t['collisions']} / {t['unnecessary_stops']} / {route}"
                         + (f" ({t['unfinished']} unfinished)" if 0 < t["unfinished"] < t["runs"] else ""))
        lines.append(_line(cells))
    return "\n".join(lines)


def _target_value(t: dict) -> str:
    v = t["value"]
    if "route time" in t["target"]:
        return f"{v:+.1%}"
    if "reaction" in t["target"]:
        return f"{_f(v, '.3f')} s"
    return str(v)


def _target_bound(t: dict) -> str:
    b = t["bound"]
    if b is None:
        return "-"
    if "route time" in t["target"]:
        return f"<= {b:+.0%}"
    if "reaction" in t["target"]:
        return f"<= {b:.3f} s"
    if "unnecessary" in t["target"]:
        return f"< {b}"
    return f"= {b}"


def targets_table(result: dict) -> str:
    pols = list(result["targets"])
    lines = [_line(["target", "bound"] + pols), _line(["---"] * (len(pols) + 2))]
    for i, t in enumerate(result["targets"][pols[0]]):
        cells = [t["target"], _target_bound(t)]
        for p in pols:
            tp = result["targets"][p][i]
            mark = "n/a" if tp["met"] is None else ("met" if tp["met"] else "NOT met")
            cells.append(f"{_target_value(tp)} ({mark})")
        lines.append(_line(cells))
    return "\n".join(lines)


def report(result: dict) -> str:
    tuned = result.get("tuned_circle")
    sweep = ""
    if tuned is not None:
        sweep = ("\n\nStop-circle sweep (smallest radius with zero collisions over the suite): "
                 + ", ".join(f"{t['radius_m']:g} m " + (f"collides ({t['collision']})" if t["collision"] else "clear")
                             for t in tuned["tried"]))
    return (f"Safety benchmark (SPEC 9.3): {len(result['scenarios'])} scenarios x {result['seeds']} seed(s), "
            f"camera {result['camera_hz']:g} Hz, detector latency {result['latency_s'] * 1e3:.0f} ms, "
            f"{result['wall_s']:.0f} s wall\n\n"
            f"Suite totals\n\n{suite_table(result)}\n\n"
            f"Per scenario: collisions / unnecessary stops / route time (s), over all seeds\n\n"
            f"{scenario_table(result)}{sweep}\n\nTargets\n\n{targets_table(result)}")


def plot(result: dict, path: str | Path, title: Optional[str] = None) -> Path:
    """Four panels over the suite, one bar per policy: collisions, unnecessary stops, route time vs none,
    median reaction time (three onsets, with the one-frame + latency budget)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    data = rows(result)
    labels = [textwrap.fill(lab, 16) for lab, _ in data]
    none_route = result["by_policy"]["none"]["route_time_s"]
    colours = ["#888888", "#d08c2c", "#e8b860", "#6a8fc7", "#2f7d4f"][: len(data)]
    fig, axes = plt.subplots(2, 2, figsize=(11, 7.5))
    x = range(len(data))

    def bars(ax, values, ylabel, texts):
        b = ax.bar(x, values, color=colours)
        ax.set_ylabel(ylabel)
        ax.set_xticks(list(x), labels, fontsize=7)
        ax.set_ylim(0, max(max(values), 1) * 1.15)
        for rect, text in zip(b, texts):
            ax.annotate(text, (rect.get_x() + rect.get_width() / 2, rect.get_height()), ha="center",
                        va="bottom", fontsize=8)

    coll = [t["collisions"] for _, t in data]
    bars(axes[0, 0], coll, "collisions while moving (robot speed > 0.05 m/s)", [str(v) for v in coll])
    unnec = [t["unnecessary_stops"] for _, t in data]
    bars(axes[0, 1], unnec, "unnecessary stops", [f"{v} of {t['stops']}" for v, (_, t) in zip(unnec, data)])
    route = [100.0 * (t["route_time_s"] / none_route - 1.0) for _, t in data]
    bars(axes[1, 0], route, "route time vs no supervisor (%)",
         [f"{v:+.0f}%" + (f"\n({t['unfinished']} unfinished)" if t["unfinished"] else "")
          for v, (_, t) in zip(route, data)])
    axes[1, 0].set_ylim(0, max(max(route), 25.0) * 1.25)
    axes[1, 0].axhline(100.0 * 0.25, color="k", ls="--", lw=0.8, label="target: +25 %")
    axes[1, 0].legend(fontsize=7, loc="upper left")
    ax = axes[1, 1]
    w = 0.27
    spec = [t["median_reaction_s"] or 0.0 for _, t in data]
    seen = [t["median_seen_reaction_s"] or 0.0 for _, t in data]
    nr = [t.get("median_no_return_reaction_s") or 0.0 for _, t in data]
    ax.bar([i - w for i in x], spec, w, label="SPEC onset (course begins)", color="#b0b0b0")
    ax.bar(list(x), seen, w, label="in-view onset (coloured)", color=colours)
    ax.bar([i + w for i in x], nr, w, label="no-return onset (hatched; < 0: stopped first)", color=colours,
           hatch="//", edgecolor="k", lw=0.3)
    ax.axhline(0.0, color="k", lw=0.5)
    ax.axhline(result["reaction_budget_s"], color="k", ls="--", lw=0.8, label="one frame + detector latency")
    ax.set_ylabel("median reaction time (s)")
    ax.set_xticks(list(x), labels, fontsize=7)
    ax.legend(fontsize=7)
    fig.suptitle(title or f"DeepSpatial safety benchmark: {len(result['scenarios'])} scenarios x "
                          f"{result['seeds']} seed(s), simulated time", fontsize=11)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
