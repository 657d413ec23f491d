"""Trajectory prediction on real pedestrians (SPEC 9.1): ``deepspatial eval-trajectories``.

Input: ``frame ped_id x y`` rows (UCY/ETH form), time = frame / frame_rate, the file's ground plane as
the odom frame (the robot does not matter here). A sample is (pedestrian p, annotation k) with at least
``history`` annotations of p up to k and p's last annotation at or after t_k + max(horizons); every
method is scored on the same samples. Ground truth at t_k + h is linear interpolation of p's annotations.

Methods: ``cv`` (velocity of the last two annotations), ``ca`` (constant acceleration through the last
three), ``paper`` (the papers' tracker + eq. 9 with the eq. 10 fix), ``default`` (the configured tracker
and predictor: Kalman + adaptive), ``damped`` (Kalman + the damped predictor) and ``kalman_cv`` (Kalman,
constant-velocity prediction). The annotations run in time order, each sample predicted at its own instant
from what was seen until then (the adaptive predictor learns from the scene as it goes). Association
``oracle``: one tracker per pedestrian (prediction alone); ``tracker``: all tokens of a frame into one
tracker, each sample scored with the track its latest token was assigned to, no confirmed track = missed,
identity switches counted (a pedestrian's confirmed track id changing). Where a method gives a sigma, the
result also has ``uncertainty``: per horizon the share inside 1 and 2 sigma and the mean NLL (SPEC 9.1).

Moving observer (``odometry``): the file's ``x y`` are in the robot's base_link at that frame and the
odometry rows ``frame x y yaw`` give base_link's pose in odom. Every frame's points go through the
project's egomotion (``perception.egomotion.Egomotion``: the pose interpolated at the frame's stamp,
``base_to_odom``) into odom before anything else, as the pipeline moves camera points; ground truth and
errors are in odom, so the figures equal those of the same people given in odom.
"""
from __future__ import annotations

import itertools
import math
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from perception.egomotion import Egomotion, base_to_odom
from perception.horizons import DEFAULT_HORIZONS_S, check_horizons
from perception.pipeline import PipelineParams
from perception.types import Box, OdomSample, Token, Track, TrackState

#: method -> (tracker kind, predictor kind), a None kind = the configured one; None = straight from the annotations.
METHODS: dict[str, Optional[tuple[Optional[str], Optional[str]]]] = {
    "cv": None,
    "ca": None,
    "paper": ("paper", "paper"),
    "default": (None, None),
    "damped": ("kalman", "damped"),
    "kalman_cv": ("kalman", "cv"),
}
ASSOCIATIONS = ("oracle", "tracker")
_BOX = Box(0.0, 0.0, 0.0, 0.0)


def load_trajectories(path: str | Path) -> np.ndarray:
    """Rows (frame, ped_id, x, y) as an (N, 4) float array; a clear error on a malformed file."""
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"{p}: no such trajectory file")
    rows = []
    with p.open() as f:
        for n, line in enumerate(f, 1):
            parts = line.split()
            if not parts:
                continue
            if len(parts) != 4:
                raise ValueError(f"{p}:{n}: expected 4 columns 'frame ped_id x y', got {len(parts)}")
            try:
                rows.append([float(v) for v in parts])
            except ValueError:
                raise ValueError(f"{p}:{n}: not a number in {line.strip()!r}") from None
    data = np.array(rows, dtype=float).reshape(-1, 4)
    if data.size == 0:
        raise ValueError(f"{p}: no annotations")
    if not np.all(np.isfinite(data)):
        raise ValueError(f"{p}: non-finite values")
    return data


def load_odometry(path: str | Path) -> np.ndarray:
    """Rows (frame, x, y, yaw) of base_link's pose in odom as an (N, 4) array, frames strictly increasing."""
    try:
        data = load_trajectories(path)
    except ValueError as err:
        raise ValueError(str(err).replace("'frame ped_id x y'", "'frame x y yaw'").replace(
            "annotations", "odometry rows")) from None
    data = data[np.argsort(data[:, 0], kind="stable")]
    if np.any(np.diff(data[:, 0]) <= 0):
        raise ValueError(f"{path}: two odometry rows for the same frame")
    return data


def observed_to_odom(data: np.ndarray, odometry: np.ndarray, frame_rate: float) -> np.ndarray:
    """Annotation rows with ``x y`` in base_link -> the same rows in odom, through ``Egomotion``.

    Odometry is fed in time order up to each annotated frame and the pose is read at that frame's stamp;
    a frame outside the odometry (no pose at its stamp) is a clear error naming it.
    """
    ego = Egomotion(history_s=max(2.0, 2.0 * float(np.max(np.diff(odometry[:, 0]), initial=0.0)) / frame_rate),
                    max_jump_m=1e9, max_jump_rad=1e9)  # replayed files: jumps are the file's, not a fault
    out = data.copy()
    frames = np.unique(data[:, 0])
    j = 0
    for f in frames:
        t = float(f / frame_rate)
        while j < len(odometry) and odometry[j, 0] <= f:
            fo, x, y, yaw = odometry[j]
            ego.add(OdomSample(stamp_s=float(fo / frame_rate), x=float(x), y=float(y), yaw=float(yaw)))
            j += 1
        if j < len(odometry):  # the next odometry row too, so a frame between two rows interpolates
            fo, x, y, yaw = odometry[j]
            if fo > f:
                ego.add(OdomSample(stamp_s=float(fo / frame_rate), x=float(x), y=float(y), yaw=float(yaw)))
                j += 1
        pose = ego.pose_at(t)
        if pose is None:
            raise ValueError(f"frame {f:g}: no odometry pose at t = {t:.3f} s (a row for every frame is needed)")
        rows = data[:, 0] == f
        pts = np.column_stack([data[rows, 2], data[rows, 3], np.zeros(int(rows.sum()))])
        out[rows, 2:4] = base_to_odom(pts, pose)[:, :2]
    return out


class _Ped:
    """One pedestrian's annotations in time order."""

    __slots__ = ("id", "t", "xy")

    def __init__(self, pid: float, t: np.ndarray, xy: np.ndarray) -> None:
        self.id, self.t, self.xy = pid, t, xy


def _pedestrians(data: np.ndarray, frame_rate: float) -> list[_Ped]:
    peds = []
    for pid in np.unique(data[:, 1]):
        rows = data[data[:, 1] == pid]
        rows = rows[np.argsort(rows[:, 0], kind="stable")]
        t = rows[:, 0] / frame_rate
        if np.any(np.diff(t) <= 0):
            raise ValueError(f"pedestrian {pid:g}: two annotations at the same frame")
        peds.append(_Ped(pid, t, rows[:, 2:4]))
    return peds


def _samples(peds: list[_Ped], history: int, h_max: float) -> list[tuple[int, int]]:
    """(pedestrian index, annotation index) pairs that qualify as samples."""
    out = []
    for i, p in enumerate(peds):
        ks = np.nonzero((np.arange(p.t.size) >= history - 1) & (p.t[-1] >= p.t + h_max - 1e-9))[0]
        out.extend((i, int(k)) for k in ks)
    return out


def _ground_truth(peds: list[_Ped], samples, H: np.ndarray) -> np.ndarray:
    gt = np.empty((len(samples), H.size, 2))
    for s, (i, k) in enumerate(samples):
        p = peds[i]
        tq = p.t[k] + H
        gt[s, :, 0] = np.interp(tq, p.t, p.xy[:, 0])
        gt[s, :, 1] = np.interp(tq, p.t, p.xy[:, 1])
    return gt


def _raw_predictions(method: str, peds: list[_Ped], samples, H: np.ndarray) -> np.ndarray:
    """cv / ca straight from the annotations, vectorised over samples."""
    i = np.array([s[0] for s in samples])
    k = np.array([s[1] for s in samples])
    t = np.stack([np.array([peds[a].t[b - j] for a, b in zip(i, k)]) for j in range(3 if method == "ca" else 2)])
    x = np.stack([np.array([peds[a].xy[b - j] for a, b in zip(i, k)]) for j in range(t.shape[0])])
    v = (x[0] - x[1]) / (t[0] - t[1])[:, None]
    pred = x[0][:, None, :] + v[:, None, :] * H[None, :, None]
    if method == "ca":
        v_prev = (x[1] - x[2]) / (t[1] - t[2])[:, None]
        a = (v - v_prev) / (0.5 * (t[0] - t[2]))[:, None]
        pred = pred + 0.5 * a[:, None, :] * (H ** 2)[None, :, None]
    return pred


def _token(x: float, y: float, t: float) -> Token:
    return Token(class_name="person", score=1.0, box=_BOX, stamp_s=t, position=(float(x), float(y), 0.0))


def _frames(peds: list[_Ped]):
    """(t, [(pedestrian index, annotation index), ...]) for every annotated instant, in time order."""
    events: dict[float, list[tuple[int, int]]] = {}
    for i, p in enumerate(peds):
        for k, t in enumerate(p.t):
            events.setdefault(round(float(t), 9), []).append((i, k))
    return sorted(events.items())


def _predict_in_time(peds: list[_Ped], samples, params: PipelineParams, kind: str, predictor_kind: str,
                     H: np.ndarray, oracle: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray, Optional[int]]:
    """Every annotation in time order through the tracker(s) and the predictor, which observes each frame's
    tracks as in the pipeline; each sample is predicted at its own instant, from what was seen until then.

    ``oracle``: one tracker per pedestrian (its token always goes to its own track, whatever its state), one
    predictor for the scene. Else all tokens of a frame go into one tracker; a sample is scored with the
    confirmed track its token was assigned to (None: missed), and identity switches are counted.
    Returns predictions (n, h, 2), sigmas (n, h), the kept mask (n,) and the switches (None for oracle)."""
    wanted = {(i, k): n for n, (i, k) in enumerate(samples)}
    pred, sigma = np.zeros((len(samples), H.size, 2)), np.ones((len(samples), H.size))
    keep = np.zeros(len(samples), dtype=bool)
    predictor = params.make_predictor(predictor_kind)
    ids = itertools.count(1).__next__
    shared = None if oracle else params.make_tracker(ids, kind=kind)
    own: dict[int, object] = {}              # oracle: pedestrian -> its tracker
    live: dict[int, list[Track]] = {}        # oracle: pedestrian -> its tracker's last tracks
    last_id: dict[int, int] = {}
    switches = 0
    for t, anns in _frames(peds):
        found: list[tuple[int, Track]] = []
        ended = []
        if oracle:
            for i, k in anns:
                tracker = own.get(i)
                if tracker is None:
                    tracker = own[i] = params.make_tracker(ids, kind=kind)
                tracks = tracker.update([_token(*peds[i].xy[k], t)], t)
                live[i] = tracks
                if (i, k) in wanted:
                    tid = tracker.assignment[0]
                    found.append((wanted[(i, k)], next(tr for tr in tracks if tr.id == tid)))
                if k == peds[i].t.size - 1:
                    ended.append(i)
            seen = [tr for trs in live.values() for tr in trs]
        else:
            seen = shared.update([_token(*peds[i].xy[k], t) for i, k in anns], t)
            by_id = {tr.id: tr for tr in seen}
            for (i, k), tid in zip(anns, shared.assignment):
                tr = by_id.get(tid)
                if tr is None or tr.state is not TrackState.CONFIRMED:
                    continue
                if i in last_id and last_id[i] != tid:
                    switches += 1
                last_id[i] = tid
                if (i, k) in wanted:
                    found.append((wanted[(i, k)], tr))
        predictor.observe(seen, t)
        for i in ended:                      # its last annotation: its tracker is done
            del own[i], live[i]
        if found:
            rows = [n for n, _ in found]
            pred[rows], sigma[rows] = predictor.predict_many([tr for _, tr in found], H, t)
            keep[rows] = True
    return pred, sigma, keep, (None if oracle else switches)


def _stats(err: np.ndarray, H: np.ndarray) -> dict:
    out = {}
    for j, h in enumerate(H):
        e = err[:, j]
        out[f"{h:g}"] = {"mean_m": float(np.mean(e)) if e.size else None,
                         "median_m": float(np.median(e)) if e.size else None}
    return out


def evaluate(data: np.ndarray, frame_rate: float, method: str = "default", association: str = "oracle",
             history: int = 8, horizons: Sequence[float] = DEFAULT_HORIZONS_S,
             params: Optional[PipelineParams] = None, odometry: Optional[np.ndarray] = None) -> dict:
    """Score one method on annotation rows (N, 4); see the module docstring for the protocol.

    ``odometry``: rows (frame, x, y, yaw); then ``data``'s x, y are in base_link (a moving observer)."""
    if not (isinstance(frame_rate, (int, float)) and math.isfinite(frame_rate) and frame_rate > 0):
        raise ValueError(f"frame_rate must be a positive number, got {frame_rate!r}")
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; expected one of {sorted(METHODS)}")
    if association not in ASSOCIATIONS:
        raise ValueError(f"unknown association {association!r}; expected one of {list(ASSOCIATIONS)}")
    if not isinstance(history, int) or history < 3:
        raise ValueError(f"history must be an integer >= 3 (ca needs three points), got {history!r}")
    H = np.array(check_horizons(horizons))
    if METHODS[method] is None and association != "oracle":
        raise ValueError(f"method {method!r} reads the annotations directly: association must be 'oracle'")
    params = params if params is not None else PipelineParams()
    if not isinstance(params, PipelineParams):
        raise TypeError("params must be a perception.pipeline.PipelineParams "
                        "(supervisor.perception_factory.pipeline_params(config) makes one)")

    if odometry is not None:
        data = observed_to_odom(data, odometry, frame_rate)
    peds = _pedestrians(data, frame_rate)
    samples = _samples(peds, history, float(H[-1]))
    result = {"method": method, "association": association, "frame_rate": frame_rate, "history": history,
              "horizons_s": H.tolist(), "samples": len(samples)}
    if not samples:
        result.update(scored=0, horizons={f"{h:g}": {"mean_m": None, "median_m": None} for h in H})
        if association == "tracker":
            result.update(missed=0, id_switches=0)
        return result
    gt = _ground_truth(peds, samples, H)
    if METHODS[method] is None:
        pred = _raw_predictions(method, peds, samples, H)
        sigma = None
        keep = np.ones(len(samples), dtype=bool)
    else:
        kind, predictor_kind = METHODS[method]
        pred, sigma, keep, switches = _predict_in_time(peds, samples, params, kind or params.tracker.kind,
                                                       predictor_kind or params.prediction.kind, H,
                                                       association == "oracle")
        if switches is not None:
            result.update(missed=int((~keep).sum()), id_switches=int(switches))
    err = np.hypot(*(pred[keep] - gt[keep]).transpose(2, 0, 1))
    result.update(scored=int(keep.sum()), horizons=_stats(err, H))
    if sigma is not None and keep.any():
        result["uncertainty"] = _calibration(err, sigma[keep], H)
    return result


def _calibration(err: np.ndarray, sigma: np.ndarray, H: np.ndarray) -> dict:
    """Per horizon: the share of ground truth inside the predicted 1- and 2-sigma circles and the mean NLL.

    The predictors' uncertainty is isotropic, sigma per axis: N(0, sigma^2 I) puts 39.3 % inside 1 sigma
    and 86.5 % inside 2 sigma (1 - exp(-k^2 / 2)); NLL = log(2 pi sigma^2) + |e|^2 / (2 sigma^2), in nats.
    """
    s = np.maximum(sigma, 1e-9)
    z = err / s
    nll = np.log(2.0 * np.pi * s * s) + 0.5 * z * z
    return {f"{h:g}": {"within_1sigma": float(np.mean(z[:, j] <= 1.0)),
                       "within_2sigma": float(np.mean(z[:, j] <= 2.0)),
                       "nll": float(np.mean(nll[:, j]))} for j, h in enumerate(H)}


def evaluate_file(path: str | Path, frame_rate: float, method: str = "default", association: str = "oracle",
                  history: int = 8, horizons: Sequence[float] = DEFAULT_HORIZONS_S,
                  config: Optional[PipelineParams] = None, odometry: Optional[str | Path] = None) -> dict:
    """``evaluate`` on a file; ``config`` is the perception parameters (None: the defaults); ``odometry``
    a ``frame x y yaw`` file of the observer's pose (then the file's points are in base_link)."""
    odom = load_odometry(odometry) if odometry is not None else None
    result = evaluate(load_trajectories(path), frame_rate, method, association, history, horizons, config, odom)
    out = {"file": Path(path).name, **result}
    if odometry is not None:
        out["odometry"] = Path(odometry).name
    return out
