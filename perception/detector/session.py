"""The onnxruntime side: the runtime module, its execution providers, a session, and the graph surgery that
re-declares a fixed export's input size."""
from __future__ import annotations

import logging
from pathlib import Path
from typing import Mapping, Optional, Sequence

from perception.detector.errors import DetectorError

log = logging.getLogger(__name__)

#: What ``providers=["auto"]`` expands to, fastest first (only those onnxruntime reports available).
AUTO_PROVIDERS: tuple[str, ...] = ("TensorrtExecutionProvider", "CUDAExecutionProvider", "CPUExecutionProvider")


def onnxruntime():
    """The ONNX runtime module (onnxruntime or onnxruntime-gpu: both are ``onnxruntime``), or a DetectorError."""
    try:
        import onnxruntime as ort
    except ImportError:
        raise DetectorError("no ONNX runtime installed: pip install 'deepspatial[cpu]' "
                            "(or 'deepspatial[gpu]' for onnxruntime-gpu on CUDA / Jetson)") from None
    return ort


def select_providers(requested: Sequence[str]) -> list[str]:
    """The requested execution providers that this onnxruntime has, in order; CPU always last as fallback."""
    ort = onnxruntime()

    available = ort.get_available_providers()
    known = set(ort.get_all_providers())
    chosen: list[str] = []
    for name in requested:
        expanded = AUTO_PROVIDERS if name == "auto" else (name,)
        for p in expanded:
            if p not in known:
                raise DetectorError(f"unknown execution provider {p!r}; onnxruntime knows {sorted(known)}")
            if p not in available:
                if name != "auto":
                    log.warning("execution provider %s is not available here; skipped", p)
                continue
            if p not in chosen:
                chosen.append(p)
    if "CPUExecutionProvider" not in chosen:
        chosen.append("CPUExecutionProvider")
    return chosen


def redeclare_input(path: Path, input_hw: tuple[int, int]) -> bytes:
    """The model at ``path`` with its image input declared ``input_hw`` (serialized, for onnxruntime).

    A YOLO export fixes its input size, but the network is convolutional (the grid comes from the input),
    so it can run smaller for speed or larger for small objects; a graph that hard-codes the size fails
    the load-time run at the new size instead. Stored shapes of inner tensors are dropped: they held the
    exported size.
    """
    try:
        import onnx
    except ImportError:
        raise DetectorError(f"{path}: running a fixed-input model at another input_size needs the onnx "
                            "package (pip install onnx), or set detector.input_size to its exported size") from None
    try:
        model = onnx.load(str(path))
    except Exception as err:
        raise DetectorError(f"{path}: not a loadable ONNX model ({type(err).__name__}: {err})") from None
    dims = model.graph.input[0].type.tensor_type.shape.dim
    dims[2].dim_value, dims[3].dim_value = input_hw
    del model.graph.value_info[:]
    for out in model.graph.output:
        for i, d in enumerate(out.type.tensor_type.shape.dim):
            if d.HasField("dim_value") and d.dim_value > 1:
                d.dim_param = f"{out.name}_{i}"
    return model.SerializeToString()


def open_session(path: Path, providers: Sequence[str], provider_options: Mapping[str, Mapping[str, str]],
                 threads: int, redeclared_hw: Optional[tuple[int, int]] = None):
    """An onnxruntime session on ``providers`` (each with its ``provider_options``, if any) with ``threads``
    intra-op threads; ``redeclared_hw``: the model's fixed input re-declared at that size."""
    ort = onnxruntime()

    if not path.is_file():
        raise DetectorError(f"{path}: no such model file")
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = threads
    opts.inter_op_num_threads = 1
    # Idle worker threads must sleep, not spin: on a small CPU spinning steals the gate's core
    # (measured in-process: +2.8 ms added gate latency with 2 spinning threads, +0.5 ms with 1).
    opts.add_session_config_entry("session.intra_op.allow_spinning", "0")
    opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    opts.log_severity_level = 3
    try:
        chosen = [(p, dict(provider_options[p])) if p in provider_options else p for p in providers]
        model = str(path) if redeclared_hw is None else redeclare_input(path, redeclared_hw)
        return ort.InferenceSession(model, sess_options=opts, providers=chosen)
    except DetectorError:
        raise
    except Exception as err:  # onnxruntime raises its own pybind types (InvalidProtobuf, Fail, ...)
        raise DetectorError(f"{path}: not a loadable ONNX model ({type(err).__name__}: {err})") from None
