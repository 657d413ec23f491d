"""Tracking quality: MOTA, IDF1, identity switches and per-frame time, the project's tracker against norfair.

    python -m benchmarks.tracker_quality [--sets smooth,turn3,turn6,instant] [--rates 15,30]
        [--people 10,50,100] [--seeds 2] [--duration 20] [--ucy DIR] [--no-synthetic] [--json FILE]
        [--tracker KEY=VALUE ...]   # a tracker setting other than its default, e.g. kalman.manoeuvre_cost=2

Both trackers get the same points. Synthetic walkers in the odom plane (density 0.1 people per m^2, speeds
1.0-1.6 m/s, 20 s by default, 3 cm Gaussian noise per axis, 5 % of detections missed at random): ``smooth`` walkers
drift their heading slowly; ``turn3`` / ``turn6`` walk straight 3-5 s, then turn 90-180 deg at 3 / 6 rad/s;
``instant`` turns 90-180 deg in one step (reversals included). The UCY files (``DEEPSPATIAL_UCY_DIR``, 2.5 Hz
hand annotations) are fed as detections as they are. Scoring is py-motmetrics (CLEAR MOT and IDF1, a hit
within 0.5 m); a tracker's output is its non-tentative tracks (the project) or its initialised objects
(norfair, Euclidean distance, 0.5 m gate, its other settings at their defaults; on UCY its best of the
gates 0.5, 0.75, 1.0, 1.5 m). Time is the tracker's ``update`` alone, median over frames.

Forecast recovery (turning sets): the pipeline's default predictor, fed the project's tracks, forecasts 1 s
ahead; its error 0.5 s after a walker's turn ends (the walker then straight for the next second) is set
against its error on walkers straight for the last 2 s and the next 1 s of the same set. The track used is
the nearest non-tentative one within 0.5 m of the walker.

norfair 2.3.0 pins numpy < 2 and filterpy < 2 in its metadata but runs on this project's numpy 2 / filterpy 2:
install it with ``pip install --no-deps norfair==2.3.0`` beside ``pip install motmetrics rich`` (the
``bench-trackers`` extra lists them).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import time
from pathlib import Path

import numpy as np

from perception.pipeline import PipelineParams
from supervisor.config import Config, merge, unflatten
from supervisor.perception_factory import pipeline_params
from perception.types import Box, Token, TrackState

SETS = ("smooth", "turn3", "turn6", "instant")
_BOX = Box(0.0, 0.0, 0.0, 0.0)
DURATION_S = 20.0
DENSITY = 0.1          # people per m^2
NOISE_M = 0.03
MISS = 0.05
HIT_M = 0.5


def walkers(kind: str, n: int, hz: float, seed: int):
    """Truth (frames, n, 2), and per walker the turn-end times and straight intervals [start, end)."""
    rng = np.random.default_rng(seed)
    side = math.sqrt(n / DENSITY)
    sub = 10                                       # integration substeps a frame
    dt = 1.0 / (hz * sub)
    steps = int(round(DURATION_S * hz)) * sub + 1
    pos = rng.uniform(0.0, side, (n, 2))
    heading = rng.uniform(-math.pi, math.pi, n)
    speed = rng.uniform(1.0, 1.6, n)
    rate = {"turn3": 3.0, "turn6": 6.0}.get(kind, math.inf)
    next_turn = rng.uniform(0.5, 4.0, n)           # time the current straight phase ends
    left = np.zeros(n)                             # angle still to turn (signed)
    drift = np.zeros(n)
    turn_ends = [[] for _ in range(n)]
    straight_from = np.zeros(n)
    straight = [[] for _ in range(n)]
    out = []
    for k in range(steps):
        t = k * dt
        if k % sub == 0:
            out.append(pos.copy())
        if kind == "smooth":
            drift += -drift * dt + 0.3 * math.sqrt(2 * dt) * rng.standard_normal(n)
            heading += drift * dt
        else:
            start = (t >= next_turn) & (left == 0.0)
            for i in np.flatnonzero(start):
                straight[i].append((straight_from[i], t))
                ang = rng.uniform(math.pi / 2, math.pi) * rng.choice((-1.0, 1.0))
                if math.isinf(rate):
                    heading[i] += ang
                    turn_ends[i].append(t)
                    straight_from[i] = t
                    next_turn[i] = t + rng.uniform(3.0, 5.0)
                else:
                    left[i] = ang
                    next_turn[i] = math.inf
            turning = left != 0.0
            if turning.any():
                step = np.clip(left[turning], -rate * dt, rate * dt)
                heading[turning] += step
                left[turning] -= step
                for i in np.flatnonzero(turning & (np.abs(left) < 1e-12)):
                    left[i] = 0.0
                    turn_ends[i].append(t + dt)
                    straight_from[i] = t + dt
                    next_turn[i] = t + dt + rng.uniform(3.0, 5.0)
        pos = pos + dt * speed[:, None] * np.column_stack([np.cos(heading), np.sin(heading)])
    for i in range(n):
        straight[i].append((straight_from[i], math.inf))
    return np.array(out), turn_ends, straight


def detections(truth: np.ndarray, seed: int):
    """Per frame: (walker ids, noisy points) with 5 % missed."""
    rng = np.random.default_rng(seed + 1000)
    frames = []
    for pts in truth:
        keep = rng.random(len(pts)) >= MISS
        ids = np.flatnonzero(keep)
        frames.append((ids, pts[ids] + rng.normal(0.0, NOISE_M, (len(ids), 2))))
    return frames


class Project:
    """The configured tracker (``tracker.kind``, default parameters), and the default predictor beside it."""

    name = "project"

    def __init__(self, hz: float, params: PipelineParams = PipelineParams()) -> None:
        self.tracker = params.make_tracker()
        self.predictor = params.make_predictor()
        self.tracks = []

    def update(self, pts: np.ndarray, stamp_s: float):
        tokens = [Token("person", 1.0, _BOX, stamp_s, None, (float(x), float(y), 0.0)) for x, y in pts]
        t0 = time.perf_counter()
        tracks = self.tracker.update(tokens, stamp_s)
        dt = time.perf_counter() - t0
        self.tracks = [t for t in tracks if t.state is not TrackState.TENTATIVE]
        self.predictor.observe(tracks, stamp_s)
        return [t.id for t in self.tracks], np.array([t.position for t in self.tracks]).reshape(-1, 2), dt

    def forecast(self, stamp_s: float, horizon_s: float):
        if not self.tracks:
            return np.zeros((0, 2)), np.zeros((0, 2))
        pos, _ = self.predictor.predict_many(self.tracks, [horizon_s], stamp_s)
        return np.array([t.position for t in self.tracks]), pos[:, 0, :]


class Norfair:
    name = "norfair"

    def __init__(self, hz: float, gate_m: float = 0.5) -> None:
        import norfair

        self._nf = norfair
        self.tracker = norfair.Tracker(distance_function="euclidean", distance_threshold=gate_m)

    def update(self, pts: np.ndarray, stamp_s: float):
        dets = [self._nf.Detection(points=p[None, :]) for p in pts]
        t0 = time.perf_counter()
        objs = self.tracker.update(dets)
        dt = time.perf_counter() - t0
        return [o.id for o in objs], np.array([o.estimate[0] for o in objs]).reshape(-1, 2), dt


def score(make, frames, stamps, truth_ids, truth_pts, forecast_at=None):
    """MOT metrics of one tracker over the frames; with ``forecast_at`` {frame: [(walker, kind)]} and truth
    1 s later, the forecast errors by kind."""
    import motmetrics as mm

    tracker = make()
    acc = mm.MOTAccumulator(auto_id=True)
    times, errs = [], {"after_turn": [], "straight": []}
    for f, ((_, pts), stamp) in enumerate(zip(frames, stamps)):
        hyp_ids, hyp_pts, dt = tracker.update(pts, stamp)
        times.append(dt)
        gt_ids, gt_pts = truth_ids[f], truth_pts[f]
        acc.update(list(gt_ids), hyp_ids, mm.distances.norm2squared_matrix(gt_pts, hyp_pts, max_d2=HIT_M ** 2))
        if forecast_at and f in forecast_at:
            now, ahead = tracker.forecast(stamp, 1.0)
            for w, kind, future in forecast_at[f]:
                if len(now) == 0:
                    continue
                d = np.hypot(*(now - gt_pts[list(gt_ids).index(w)]).T)
                j = int(np.argmin(d))
                if d[j] <= HIT_M:
                    errs[kind].append(float(np.hypot(*(ahead[j] - future))))
    m = mm.metrics.create().compute(acc, metrics=["mota", "idf1", "num_switches"], name="x")
    out = {"mota": float(m["mota"].iloc[0]), "idf1": float(m["idf1"].iloc[0]),
           "id_switches": int(m["num_switches"].iloc[0]), "ms_per_frame": 1e3 * float(np.median(times))}
    if forecast_at:
        out["forecast_1s_after_turn_m"] = float(np.mean(errs["after_turn"])) if errs["after_turn"] else None
        out["forecast_1s_straight_m"] = float(np.mean(errs["straight"])) if errs["straight"] else None
        out["forecast_samples"] = [len(errs["after_turn"]), len(errs["straight"])]
    return out


def forecast_samples(truth, turn_ends, straight, hz):
    """{frame: [(walker, 'after_turn' | 'straight', truth 1 s later)]} of the forecast recovery check."""
    n_frames = len(truth)
    ahead = int(round(hz))
    out: dict[int, list] = {}
    for w, (ends, spans) in enumerate(zip(turn_ends, straight)):
        for te in ends:
            f = int(math.ceil((te + 0.5) * hz - 1e-9))
            t = f / hz
            if f + ahead < n_frames and any(s <= te + 1e-9 and t + 1.0 < e for s, e in spans):
                out.setdefault(f, []).append((w, "after_turn", truth[f + ahead, w]))
        for s, e in spans:
            first = int(math.ceil((s + 2.0) * hz))
            for f in range(first, min(n_frames - ahead, int(min(e - 1.0, DURATION_S) * hz)), max(1, int(hz // 2))):
                out.setdefault(f, []).append((w, "straight", truth[f + ahead, w]))
    return out


PARAMS = PipelineParams()   # --tracker overrides these


def synthetic(kind, n, hz, seed):
    truth, turn_ends, straight = walkers(kind, n, hz, seed)
    frames = detections(truth, seed)
    stamps = [f / hz for f in range(len(truth))]
    ids = [np.arange(n)] * len(truth)
    fa = forecast_samples(truth, turn_ends, straight, hz) if kind != "smooth" else None
    return {
        "project": score(lambda: Project(hz, PARAMS), frames, stamps, ids, list(truth), fa),
        "norfair": score(lambda: Norfair(hz), frames, stamps, ids, list(truth)),
    }


def ucy(path: Path):
    """One UCY file as detections (time = frame / 25): the project, and norfair at its best gate."""
    data = np.loadtxt(path)
    frames_no = np.unique(data[:, 0])
    frames, ids, pts, stamps = [], [], [], []
    for fno in frames_no:
        rows = data[data[:, 0] == fno]
        frames.append((rows[:, 1].astype(int), rows[:, 2:4]))
        ids.append(rows[:, 1].astype(int))
        pts.append(rows[:, 2:4])
        stamps.append(float(fno) / 25.0)
    out = {"project": score(lambda: Project(2.5, PARAMS), frames, stamps, ids, pts)}
    best = None
    for gate in (0.5, 0.75, 1.0, 1.5):
        r = score(lambda: Norfair(2.5, gate), frames, stamps, ids, pts)
        r["gate_m"] = gate
        if best is None or r["mota"] > best["mota"]:
            best = r
    out["norfair"] = best
    return out


def _avg(rows):
    keys = [k for k in rows[0] if isinstance(rows[0][k], (int, float)) and rows[0][k] is not None]
    out = {k: float(np.mean([r[k] for r in rows if r.get(k) is not None])) for k in keys}
    out["id_switches"] = int(sum(r["id_switches"] for r in rows))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sets", default=",".join(SETS))
    ap.add_argument("--rates", default="15,30")
    ap.add_argument("--people", default="10,50,100")
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--ucy", default=os.environ.get("DEEPSPATIAL_UCY_DIR", ""))
    ap.add_argument("--no-synthetic", action="store_true")
    ap.add_argument("--json", default="")
    ap.add_argument("--duration", type=float, default=20.0, help="seconds of synthetic walking (default 20)")
    ap.add_argument("--tracker", action="append", default=[], metavar="KEY=VALUE",
                    help="a tracker setting (tracker.* of the config), checked by the config model")
    a = ap.parse_args()
    global DURATION_S, PARAMS
    DURATION_S = a.duration
    if a.tracker:   # "kalman.manoeuvre_cost=2": dotted keys of the tracker section, through the one config model
        PARAMS = pipeline_params(merge(Config(), {"tracker": unflatten(dict(kv.split("=", 1) for kv in a.tracker))}))
    if a.tracker:
        print(f"tracker settings: {', '.join(a.tracker)}")
    results = {}
    if not a.no_synthetic:
        for kind in a.sets.split(","):
            for hz in (float(r) for r in a.rates.split(",")):
                for n in (int(p) for p in a.people.split(",")):
                    runs = [synthetic(kind, n, hz, s) for s in range(a.seeds)]
                    res = {who: _avg([r[who] for r in runs]) for who in ("project", "norfair")}
                    results[f"{kind} {hz:g}Hz {n}"] = res
                    _print(f"{kind} {hz:g}Hz {n}", res)
    if a.ucy:
        for path in sorted(Path(a.ucy).glob("*.txt")):
            res = ucy(path)
            results[f"ucy {path.stem}"] = res
            _print(f"ucy {path.stem}", res)
    if a.json:
        Path(a.json).write_text(json.dumps(results, indent=1))


def _print(name, res):
    p, n = res["project"], res["norfair"]
    extra = ""
    if p.get("forecast_1s_after_turn_m") is not None and p.get("forecast_1s_straight_m"):
        extra = (f" | forecast after turn / straight {p['forecast_1s_after_turn_m']:.3f} / "
                 f"{p['forecast_1s_straight_m']:.3f} m = {p['forecast_1s_after_turn_m'] / p['forecast_1s_straight_m']:.2f}x")
    gate = f" (gate {n['gate_m']:g})" if "gate_m" in n else ""
    print(f"| {name} | {p['mota']:.3f} / {p['idf1']:.3f} / {p['id_switches']} / {p['ms_per_frame']:.2f} ms | "
          f"{n['mota']:.3f} / {n['idf1']:.3f} / {n['id_switches']} / {n['ms_per_frame']:.2f} ms{gate}{extra} |",
          flush=True)


if __name__ == "__main__":
    main()
