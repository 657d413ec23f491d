"""Detector latency on 640x480 RGB-D frames, and frame -> tokens -> tracks, on this machine's CPU.

Frames come from the synthetic camera (a person walking towards it from 6 m, another crossing, a cup);
they are rendered before timing starts. Prints median and p99 (ms) per stage. Not a test: figures for
the README. Run: DEEPSPATIAL_MODEL=... .venv/bin/python -m benchmarks.detector_latency [--frames N]
"""
from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np

from perception.detector import Detector, Workspace, letterbox_into
from sim.sensors.camera import SceneObject, SyntheticCamera


def stats(times_ms: list[float]) -> str:
    return f"median {np.median(times_ms):6.2f} ms  p99 {np.percentile(times_ms, 99):6.2f} ms"


def scene(i: int, rate_hz: float) -> list[SceneObject]:
    t = i / rate_hz
    walker = SceneObject("person", (0.3, 0.0, 6.0 - (1.2 * t) % 4.5))
    crosser = SceneObject("person", (-2.0 + (0.8 * t) % 4.0, 0.05, 4.0))
    return [walker, crosser, SceneObject("cup", (0.5, 0.25, 1.2))]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--threads", type=int, default=2, help="onnxruntime intra-op threads")
    ap.add_argument("--model", default=os.environ.get("DEEPSPATIAL_MODEL"))
    args = ap.parse_args()
    if not args.model:
        raise SystemExit("set DEEPSPATIAL_MODEL or pass --model (run `deepspatial model fetch` first)")
    det = Detector(args.model, intra_op_threads=args.threads)
    cam = SyntheticCamera(seed=0)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, "
          f"load average {load:.2f} at start; {det}")

    render_ms, frames = [], []
    for i in range(args.frames):
        t0 = time.perf_counter()
        frames.append(cam.render(scene(i, 15.0), stamp_s=i / 15.0))
        render_ms.append((time.perf_counter() - t0) * 1e3)
    print(f"render (sim.sensors.camera, 640x480, 3 objects)    {stats(render_ms)}")
    close_ms = []
    for i in range(min(args.frames, 100)):
        t0 = time.perf_counter()
        cam.render([SceneObject("person", (0.0, 0.0, 1.0))])
        close_ms.append((time.perf_counter() - t0) * 1e3)
    print(f"render (a person at 1 m filling the frame) {stats(close_ms)}")

    for f in frames[:10]:
        det.detect(f.color)  # warm-up
    pre_ms, infer_ms, post_ms, detect_ms, found = [], [], [], [], 0
    blob, work = np.empty((1, 3, *det.input_hw), np.float32), Workspace()
    for f in frames:
        t0 = time.perf_counter()
        lb = letterbox_into(f.color, blob, det.decoder.preprocess, flip_channels=True, work=work)
        t1 = time.perf_counter()
        out = det._run(blob)
        t2 = time.perf_counter()
        det.postprocess(out, lb)
        t3 = time.perf_counter()
        found += len(det.detect(f.color))
        t4 = time.perf_counter()
        pre_ms.append((t1 - t0) * 1e3)
        infer_ms.append((t2 - t1) * 1e3)
        post_ms.append((t3 - t2) * 1e3)
        detect_ms.append((t4 - t3) * 1e3)
    print(f"detector letterbox                        {stats(pre_ms)}")
    print(f"detector inference ({det.input_hw[0]}x{det.input_hw[1]}, {args.threads} threads)   {stats(infer_ms)}")
    print(f"detector decode + NMS                     {stats(post_ms)}")
    print(f"detector total (detect())                 {stats(detect_ms)}  ({found / len(frames):.2f} boxes/frame)")

    try:
        from perception.egomotion import CameraExtrinsic
        from perception.lexical import LexicalParams, tokens_for_frame
        from perception.pipeline import Pipeline
        from perception.types import RobotState
    except ImportError as err:
        print(f"frame -> tokens: skipped ({err})")
        return
    params, extrinsic = LexicalParams(), CameraExtrinsic()
    pipeline = Pipeline.build()
    tok_ms, track_ms, n_tracks = [], [], 0
    for f in frames:
        robot = RobotState(0.0, 0.0, 0.0, 0.0, 0.0, f.stamp_s)
        t0 = time.perf_counter()
        tokens = tokens_for_frame(det.detect(f.color), f.depth_mm, f.intrinsics, f.stamp_s, f.color, params,
                                  robot, extrinsic, skip_invalid=True)
        t1 = time.perf_counter()
        out = pipeline.step(tokens, f.stamp_s, robot)
        t2 = time.perf_counter()
        tok_ms.append((t1 - t0) * 1e3)
        track_ms.append((t2 - t0) * 1e3)
        n_tracks = len(out.tracks)
    print(f"frame -> tokens (detector + lexical)      {stats(tok_ms)}")
    print(f"frame -> tracks + forecasts               {stats(track_ms)}  ({n_tracks} tracks at the end)")


if __name__ == "__main__":
    main()
