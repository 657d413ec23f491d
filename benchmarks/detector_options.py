"""Detector options against the FP32 416 reference: detection quality kept, and what each one costs.

For each option (input size and height, FP32 or int8, intra-op threads) on the detection-quality set
(``sim.bench.photo_set``: real photos framed 640x480 + rendered frames of a person walking from 8 m to 2 m):

- recall: the share of the FP32 416 model's boxes (score >= 0.5) found again, same class, IoU >= 0.5
  (issue 16's rule: an option can be the default only at >= 95 %);
- cost of ``Detector.detect`` on a 640x480 frame: wall median / p99 and the process CPU time per call
  (all threads), with the letterbox / inference / postprocess split.

int8 models are made with ``deepspatial model quantize`` (``deepspatial.quantize``) into a temp dir.
The machine is shared: the load average is printed before and after.
Run: DEEPSPATIAL_MODEL=... .venv/bin/python -m benchmarks.detector_options [--sizes 416,320] [--calls 200]
"""
from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np


def cost(detector, images, calls: int) -> dict[str, float]:
    for img in images[:5]:
        detector.detect(img.rgb)
    wall, cpu, stages = [], [], {"letterbox": [], "inference": [], "postprocess": []}
    for k in range(calls):
        rgb = images[k % len(images)].rgb
        w0, c0 = time.perf_counter(), time.process_time()
        detector.detect(rgb)
        wall.append((time.perf_counter() - w0) * 1e3)
        cpu.append((time.process_time() - c0) * 1e3)
        for name in stages:
            stages[name].append(detector.last_timings_ms[name])
    out = {"wall_median": np.median(wall), "wall_p99": np.percentile(wall, 99), "cpu_median": np.median(cpu)}
    out.update({f"{k}_median": np.median(v) for k, v in stages.items()})
    return out


def size_of(spec: str) -> tuple[int, float]:
    """'320' -> (320, 1.0): square; '320x256' -> (320, 0.8): input_size 320, input_aspect 256 / 320."""
    w, _, h = spec.partition("x")
    return int(w), int(h) / int(w) if h else 1.0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", default="416,384,352,320,320x256,288,256",
                    help="FP32 inputs: W (square) or WxH (detector.input_size, input_aspect H/W)")
    ap.add_argument("--int8", default="416,320", help="input sizes to try as int8 ('' = none)")
    ap.add_argument("--threads", default="1,2")
    ap.add_argument("--calls", type=int, default=200, help="timed detect calls per option")
    args = ap.parse_args()
    model = os.environ.get("DEEPSPATIAL_MODEL")
    if not model:
        raise SystemExit("set DEEPSPATIAL_MODEL to the detector model (make sets it from ../shared/models)")
    from deepspatial.quantize import quantize
    from perception.detector import Detector
    from sim.bench import photo_set

    print(f"{os.cpu_count()} CPUs, load average %.2f %.2f %.2f" % os.getloadavg())
    images = photo_set.quality_set()
    reference = Detector(model, input_size=416, input_aspect=1.0, intra_op_threads=1)
    ref_boxes = [photo_set.reference_boxes(reference.detect(img.rgb)) for img in images]
    print(f"quality set: {len(images)} images, {sum(map(len, ref_boxes))} reference boxes (FP32 416, score >= 0.5)")
    threads = [int(t) for t in args.threads.split(",")]
    options = [(f"FP32 {s}", model, *size_of(s)) for s in args.sizes.split(",")]
    with tempfile.TemporaryDirectory() as tmp:
        for s in filter(None, args.int8.split(",")):
            options.append((f"int8 {s}", str(quantize(model, Path(tmp) / f"int8_{s}.onnx", int(s))), int(s), 1.0))
        print(f"{'option':13s} {'recall':>16s}  {'threads':>7s}  {'wall med':>8s} {'p99':>6s} {'CPU med':>8s}  "
              "letterbox inference postprocess (median ms)")
        for name, path, size, aspect in options:
            found = photo_set.recall(images, ref_boxes, Detector(path, input_size=size, input_aspect=aspect,
                                                                 intra_op_threads=1).detect)
            for n in threads:
                c = cost(Detector(path, input_size=size, input_aspect=aspect, intra_op_threads=n), images, args.calls)
                print(f"{name:13s} {str(found):>16s}  {n:7d}  {c['wall_median']:8.2f} {c['wall_p99']:6.2f} "
                      f"{c['cpu_median']:8.2f}  {c['letterbox_median']:9.2f} {c['inference_median']:9.2f} "
                      f"{c['postprocess_median']:11.2f}")
            if found.missed:
                print(f"{'':13s} missed: {'; '.join(found.missed[:6])}{' ...' if len(found.missed) > 6 else ''}")
    print("load average %.2f %.2f %.2f" % os.getloadavg())


if __name__ == "__main__":
    main()
