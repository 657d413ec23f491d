"""The ``detector`` section of the config: which model, how it is read and run."""
from __future__ import annotations

import math
from typing import Literal, Optional

from pydantic import Field

from perception.decoders import DECODERS
from perception.params import Params


class DetectorParams(Params):
    """The ``detector`` section: which model, how it is read and run. ``model_path`` None: the environment
    variable, then the user cache (``deepspatial.model_store``)."""

    model_path: Optional[str] = None
    layout: Literal[("auto", *DECODERS)] = "auto"  # type: ignore[valid-type]  # auto or a decoder's name
    input_size: int = Field(320, ge=32, le=4096, multiple_of=32)  # 640x480 halves exactly: see README
    # the network input's height / width (the height rounded up to a multiple of 32); 1: square. 0.75 fits a 4:3
    # camera: 640x480 halved is 320x240 in a 320x256 input, where a square one pads 80 rows (README)
    input_aspect: float = Field(0.75, ge=0.25, le=1.0)
    score_threshold: float = Field(0.3, gt=0.0, le=1.0)
    iou_threshold: float = Field(0.45, gt=0.0, le=1.0)
    classes: Optional[list[str]] = None
    intra_op_threads: int = Field(1, ge=1, le=64)  # at 30 Hz 2 threads cost 25 % more CPU for no speed: README
    # frames beyond this rate are coasted, not detected (perception.detection_rate); 0: detect every frame
    max_rate_hz: float = Field(0.0, ge=0.0, le=1000.0)
    providers: list[str] = Field(default_factory=lambda: ["CPUExecutionProvider"])

    @property
    def input_height(self) -> int:
        """The network input's height: ``input_size * input_aspect`` rounded up to the models' stride, 32."""
        return max(32, 32 * math.ceil(self.input_size * self.input_aspect / 32 - 1e-9))
