"""Cost of the lexical step (detections -> tokens in odom) per frame, 640x480, 1/10/100 boxes.

Prints one line per case: median and p99 in ms. Not a test: figures for the README (SPEC 9.2).
Run: .venv/bin/python -m benchmarks.lexical_cost
"""
from __future__ import annotations

import time

import numpy as np

from perception.egomotion import CameraExtrinsic, Egomotion
from perception.lexical import LexicalParams, tokens_for_frame
from perception.types import Box, Detection, Intrinsics, OdomSample


def main() -> None:
    rng = np.random.default_rng(0)
    w, h = 640, 480
    depth = rng.integers(300, 6000, (h, w)).astype(np.uint16)
    depth[rng.random((h, w)) < 0.1] = 0
    colour = rng.integers(0, 255, (h, w, 3)).astype(np.uint8)
    k = Intrinsics(615.0, 615.0, 319.5, 239.5, w, h)
    ego = Egomotion(CameraExtrinsic())
    for i in range(100):
        ego.add(OdomSample(i * 0.02, i * 0.01, 0.0, 0.0, 0.5, 0.0))
    for n in (1, 10, 100):
        dets = [Detection(Box(rng.uniform(60, 580), rng.uniform(110, 370), 100, 200), "person", 0.9)
                for _ in range(n)]
        for frac, est in ((0.2, "median"), (0.6, "median"), (0.2, "mean")):
            params = LexicalParams(crop_fraction=frac, estimator=est)
            times = []
            for _ in range(200 if n < 100 else 40):
                t0 = time.perf_counter()
                pose = ego.pose_at(1.5)
                tokens_for_frame(dets, depth, k, 1.5, colour, params, pose, ego.extrinsic)
                times.append((time.perf_counter() - t0) * 1e3)
            print(f"lexical  boxes={n:3d}  crop={frac:.1f} {est:6s}  median {np.median(times):6.2f} ms"
                  f"  p99 {np.percentile(times, 99):6.2f} ms")


if __name__ == "__main__":
    main()
