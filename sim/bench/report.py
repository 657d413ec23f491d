"""The benchmark's views: a terminal summary that fits 100 columns, markdown tables for bench.md and the README,
and one PNG figure. The metrics are defined in docs/bench.md.

Pure functions of the ``sim.bench.suite.run_bench`` result; matplotlib is imported only to draw (Agg backend).
"""
from __future__ import annotations

from pathlib import Path
from typing import Optional

from sim.bench.policies import DISPLAY_NAMES

_COLUMNS = ("policy", "collisions", "min clearance (m)", "stops", "unnecessary stops", "stopped (s)",
            "median reaction, course onset (s)", "median reaction, in-view onset (s)",
            "median reaction, no-return onset (s)", "no-return: pre-empted / stopped first / late / missed",
            "missed reactions",
            "route time (s)", "vs none", "unfinished runs", "logged episodes")
#: The terminal's columns: (header, width); short headers, each defined in docs/bench.md.
_TERMINAL = (("policy", 13), ("collisions", 10), ("clearance m", 11), ("stops", 5), ("unneeded", 8),
             ("reaction s", 10), ("no-return s", 11), ("route", 7), ("unfinished", 10))
TERMINAL_WIDTH = 100


def _f(v, fmt: str = ".2f") -> str:
    if v is None:
        return "-"
    if isinstance(v, float) and v == float("inf"):
        return "inf"
    return format(v, fmt)


def names(result: dict) -> dict[str, str]:
    """Policy key -> its one display name (bench.json's ``policies``; older files fall back to the suite's)."""
    return DISPLAY_NAMES | result.get("policies", {})


def keyed_rows(result: dict) -> list[tuple[str, str, dict]]:
    """(key, name, totals) in report order: none, the circle, the tuned circle, paper, paper hybrid, default."""
    bp, name = result["by_policy"], names(result)
    keys = ["none", "stop_circle"]
    tuned = result.get("tuned_circle")
    totals = dict(bp)
    if tuned and tuned["totals"] is not None:
        keys.append("stop_circle_tuned")
        totals["stop_circle_tuned"] = tuned["totals"]
    keys += [p for p in ("paper", "paper_hybrid") if p in bp] + ["default"]
    return [(k, name[k], totals[k]) for k in keys]


def rows(result: dict) -> list[tuple[str, dict]]:
    """(name, totals) in report order (``keyed_rows`` without the keys)."""
    return [(label, t) for _, label, t in keyed_rows(result)]


def _radii(result: dict) -> str:
    tuned = result.get("tuned_circle")
    text = f"stop circle r = {result['stop_circle_radius_m']:g} m"
    if tuned and tuned["totals"] is not None:
        text += f", tuned circle r = {tuned['radius_m']:g} m (the smallest with zero collisions)"
    return text


def terminal_table(result: dict) -> str:
    """The suite totals in aligned columns under 100 characters: collisions, clearance, stops, median in-view and
    no-return reactions, route time against no supervisor. The full table is bench.md's."""
    none_route = result["by_policy"]["none"]["route_time_s"]
    widths = [w for _, w in _TERMINAL]

    def line(cells) -> str:
        first, *rest = cells
        return (f"{first:<{widths[0]}}" + "".join(f" {c:>{w}}" for c, w in zip(rest, widths[1:]))).rstrip()

    lines = [line([h for h, _ in _TERMINAL]), line(["-" * w for w in widths])]
    for label, t in rows(result):
        lines.append(line([label[:widths[0]], t["collisions"], _f(t["min_clearance_m"]), t["stops"],
                           t["unnecessary_stops"], _f(t["median_seen_reaction_s"]),
                           _f(t["median_no_return_reaction_s"]), f"{t['route_time_s'] / none_route - 1:+.1%}",
                           t["unfinished"]]))
    return "\n".join(lines)


def terminal_report(result: dict, folder: Optional[Path] = None) -> str:
    """What ``deepspatial bench`` prints: the setting, the totals, each target met or not, where the rest is."""
    lines = [_setting(result), _radii(result), ""]
    for policy, targets in result["targets"].items():
        met = [t for t in targets if t["met"]]
        missed = [t["target"] for t in targets if t["met"] is False]
        lines.append(f"targets, {names(result)[policy]}: {len(met)} of {len(targets)} met"
                     + (f"; not met: {len(missed)}" if missed else ""))
    lines.append("reaction s: median, in-view onset; no-return s: median, < 0 = stopped before contact was "
                 "unavoidable; route: vs no supervisor (metrics: docs/bench.md)")
    if folder is not None:
        lines.append(f"every table (per scenario, targets, three onsets): {Path(folder) / 'bench.md'}")
        lines.append(f"wrote {Path(folder)}/: bench.json, bench.md, bench.png")
    two = (result.get("two_cameras") or {}).get("runs") or []
    if two:
        lines.append(f"default with a rear camera too, every suite scenario: {sum(r['collisions'] for r in two)} "
                     f"collision(s), {sum(r['unnecessary_stops'] for r in two)} unnecessary stop(s) in {len(two)} runs")
    head, tail = lines[:3], lines[3:]
    cover = coverage_table(result)
    return "\n".join([_wrap(line) for line in head] + [terminal_table(result), ""] + [_wrap(line) for line in tail]
                     + (["", "where no camera sees:", cover] if cover else []))


def _wrap(line: str) -> str:
    import textwrap

    return "\n".join(textwrap.wrap(line, TERMINAL_WIDTH, subsequent_indent="  ")) if line else line


def _setting(result: dict) -> str:
    return (f"Safety benchmark: {len(result['scenarios'])} scenarios x {result['seeds']} seed(s), "
            f"camera {result['camera_hz']:g} Hz, detector latency {result['latency_s'] * 1e3:.0f} ms, "
            f"{result['wall_s']:.0f} s wall")


def _line(cells) -> str:
    return "| " + " | ".join(str(c) for c in cells) + " |"


def suite_table(result: dict) -> str:
    none_route = result["by_policy"]["none"]["route_time_s"]
    lines = [_line(_COLUMNS), _line(["---"] * len(_COLUMNS))]
    for label, t in rows(result):
        events = "-" if label == names(result)["none"] else t["events"]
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
    lines = [_line(["scenario"] + [names(result)[p] for p in pols]), _line(["---"] * (len(pols) + 1))]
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
    lines = [_line(["target", "bound"] + [names(result)[p] for p in pols]), _line(["---"] * (len(pols) + 2))]
    for i, t in enumerate(result["targets"][pols[0]]):
        cells = [t["target"], _target_bound(t)]
        for p in pols:
            if i >= len(result["targets"][p]):   # a target of one policy only (the rear camera's: the default's)
                cells.append("-")
                continue
            tp = result["targets"][p][i]
            mark = "n/a" if tp["met"] is None else ("met" if tp["met"] else "NOT met")
            cells.append(f"{_target_value(tp)} ({mark})")
        lines.append(_line(cells))
    return "\n".join(lines)


def coverage_table(result: dict, section: str = "coverage") -> str:
    """Per scenario and camera count (no supervisor / the default with the front camera / front and rear):
    ``coverage``, where no camera sees; ``two_cameras``, every suite scenario with the rear camera too."""
    totals = (result.get(section) or {}).get("totals") or []
    if not totals:
        return ""
    label = {0: "no supervisor", 1: "front", 2: "front + rear"}
    lines = [_line(["scenario", "cameras", "runs", "collisions", "unnecessary stops", "contact m/s", "clearance m",
                    "unseen events"]), _line(["---"] * 8)]
    for t in totals:
        lines.append(_line([t["scenario"], label.get(t["cameras"], t["cameras"]), t["runs"], t["collisions"],
                            t.get("unnecessary_stops", "-"), _f(t["max_contact_speed_mps"]), _f(t["min_clearance_m"]),
                            "-" if t["unseen_events"] is None else t["unseen_events"]]))
    return "\n".join(lines)


def report(result: dict) -> str:
    """bench.md: the setting, the full suite table, per scenario, the circle sweep and the targets."""
    tuned = result.get("tuned_circle")
    sweep = ""
    if tuned is not None:
        sweep = ("\n\nStop-circle sweep (smallest radius with zero collisions over the suite): "
                 + ", ".join(f"{t['radius_m']:g} m " + (f"collides ({t['collision']})" if t["collision"] else "clear")
                             for t in tuned["tried"]))
    return (f"# {_setting(result)}\n\n{_radii(result)}. The metrics are defined in docs/bench.md.\n\n"
            f"## Suite totals\n\n{suite_table(result)}\n\n"
            f"## Per scenario: collisions / unnecessary stops / route time (s), over all seeds\n\n"
            f"{scenario_table(result)}{sweep}\n\n## Targets\n\n{targets_table(result)}"
            + (f"\n\n## Where no camera sees (coverage.unseen: slow)\n\n{coverage_table(result)}"
               if coverage_table(result) else "")
            + (f"\n\n## Every scenario with a rear camera too (the default)\n\n{coverage_table(result, 'two_cameras')}"
               if coverage_table(result, "two_cameras") else ""))


#: One colour per policy key in the figure: greys and oranges for the baselines, blues for the papers' method,
#: a strong green kept for the default alone.
COLOURS = {"none": "#9e9e9e", "stop_circle": "#d08c2c", "stop_circle_tuned": "#f0c070", "paper": "#7fa6d9",
           "paper_hybrid": "#3f5f9f", "default": "#1b7f3b"}


def plot(result: dict, path: str | Path, title: Optional[str] = None) -> Path:
    """Four panels over the suite, one bar per policy (each in its own colour, named as in the tables):
    collisions, unnecessary stops, route time vs none, median reaction time (three onsets, with the
    one-frame + latency budget). Every panel is lower-is-better and says so."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    data = keyed_rows(result)
    labels = [label.replace(" ", "\n", 1) for _, label, _ in data]
    colours = [COLOURS.get(key, "#555555") for key, _, _ in data]
    none_route = result["by_policy"]["none"]["route_time_s"]
    fig, axes = plt.subplots(2, 2, figsize=(12, 8))
    x = list(range(len(data)))

    def bars(ax, values, title, texts):
        b = ax.bar(x, values, color=colours, edgecolor="k", lw=0.4)
        ax.set_title(title + " (lower is better)", fontsize=10)
        ax.set_xticks(x, labels, fontsize=8)
        ax.set_ylim(0, max(max(values), 1) * 1.2)
        for rect, text in zip(b, texts):
            ax.annotate(text, (rect.get_x() + rect.get_width() / 2, rect.get_height()), ha="center",
                        va="bottom", fontsize=8, xytext=(0, 2), textcoords="offset points")

    coll = [t["collisions"] for _, _, t in data]
    bars(axes[0, 0], coll, "collisions while moving", [str(v) for v in coll])
    unnec = [t["unnecessary_stops"] for _, _, t in data]
    bars(axes[0, 1], unnec, "unnecessary stops", [f"{v} of {t['stops']}" for v, (_, _, t) in zip(unnec, data)])
    route = [100.0 * (t["route_time_s"] / none_route - 1.0) for _, _, t in data]
    bars(axes[1, 0], route, "route time vs no supervisor, %",
         [f"{v:+.0f}%" + (f"\n{t['unfinished']} unfinished" if t["unfinished"] else "")
          for v, (_, _, t) in zip(route, data)])
    axes[1, 0].set_ylim(0, max(max(route), 25.0) * 1.35)
    axes[1, 0].axhline(100.0 * 0.25, color="k", ls="--", lw=0.8, label="target: at most +25 %")
    axes[1, 0].legend(fontsize=8, loc="upper left")
    ax = axes[1, 1]
    w = 0.27
    course = [t["median_reaction_s"] or 0.0 for _, _, t in data]
    seen = [t["median_seen_reaction_s"] or 0.0 for _, _, t in data]
    nr = [t.get("median_no_return_reaction_s") or 0.0 for _, _, t in data]
    ax.bar([i - w for i in x], course, w, label="course onset (grey)", color="#c8c8c8", edgecolor="k", lw=0.3)
    ax.bar(x, seen, w, label="in-view onset (policy colour)", color=colours, edgecolor="k", lw=0.3)
    ax.bar([i + w for i in x], nr, w, label="no-return onset (hatched; < 0: stopped first)", color=colours,
           hatch="//", edgecolor="k", lw=0.3)
    ax.axhline(0.0, color="k", lw=0.5)
    ax.axhline(result["reaction_budget_s"], color="k", ls="--", lw=0.8, label="one frame + detector latency")
    ax.set_title("median reaction time, s (lower is better)", fontsize=10)
    ax.set_xticks(x, labels, fontsize=8)
    low, high = min(nr + [0.0]), max(course + seen + [result["reaction_budget_s"]])
    ax.set_ylim(low * 1.15 - 0.1, high + (high - low) * 0.45 + 0.1)  # headroom for the legend
    ax.legend(fontsize=7, loc="upper right", ncol=2)
    fig.suptitle(title or f"DeepSpatial safety benchmark: {len(result['scenarios'])} scenarios x "
                          f"{result['seeds']} seed(s), simulated time", fontsize=12)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
