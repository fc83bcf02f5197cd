"""What a run reports: :class:`PipelineInfo` before its first frame and :class:`RunSummary`
after its last (handed to the ``stabflow_start_pipeline`` and ``stabflow_finish_pipeline`` hooks,
and returned by :meth:`stabflow.Pipeline.run`). Plain records, importing nothing of stabflow's."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np


@dataclass
class PipelineInfo:
    """Handed to ``stabflow_start_pipeline`` and ``stabflow_finish_pipeline``."""

    input: Path
    output: Path
    stages: dict[str, str]  # kind -> stage name
    two_pass: bool
    # Frames between a frame's decoding and its output (the smoother's lookahead) in a single
    # pass; None in two passes (the whole clip is analysed first).
    latency: int | None = None


@dataclass
class RunSummary:
    input: str
    output: str
    frames: int
    seconds: float
    fps: float
    analysis_fps: float
    weak_frames: int
    cuts: int
    warnings: list[str] = field(default_factory=list)
    crop: dict | None = None  # the compensator's crop: min, mean, max share of each dimension
    border: dict | None = None  # share of output pixels not showing the frame: mean, max
    filled: dict | None = None  # share of output pixels taken from other frames: mean, max
    components: tuple[str, ...] = ("x", "y", "theta")  # what a row of path and desired holds
    latency: int | None = None  # frames each frame waited for later ones (None: two passes)
    latency_ms: float | None = None  # the same at the input's frame rate
    # live input: measured from each frame's arrival to the encoder, ms: mean, max
    latency_measured: dict | None = None
    dropped: int = 0  # live input: frames dropped as they came, the run being behind
    path: np.ndarray | None = field(default=None, repr=False)  # (N, C) accumulated camera path
    desired: np.ndarray | None = field(default=None, repr=False)  # (N, C) smoothed path

    def as_dict(self) -> dict:
        data = asdict(self)
        data.pop("path"), data.pop("desired")
        return data

    def line(self) -> str:
        flagged = f", {self.weak_frames} weak" if self.weak_frames else ""
        cuts = f", {self.cuts} cuts" if self.cuts else ""
        passes = ", two passes" if self.latency is None else f", latency {self.latency} frames"
        if self.latency_ms is not None:
            passes += f" ({self.latency_ms:g} ms)"
        if self.latency_measured is not None:
            passes += (f", each frame encoded {self.latency_measured['mean']:g} ms after it "
                       f"arrived (at most {self.latency_measured['max']:g})")
        if self.dropped:
            passes += f", {self.dropped} dropped"
        return (f"{self.frames} frames in {self.seconds:.1f} s ({self.fps:.1f} fps{flagged}{cuts}"
                f"{', %d warnings' % len(self.warnings) if self.warnings else ''}"
                f"{self._framing_text()}{passes}) -> {self.output}")

    def _framing_text(self) -> str:
        """``, crop 8.0 %`` (static) or ``, crop 2.1-8.0 % (mean 5.2 %)``, and the border."""
        if not self.crop:
            return ""
        low, mean, high = (100 * self.crop[k] for k in ("min", "mean", "max"))
        text = f", crop {high:.1f} %" if high - low < 0.05 else \
            f", crop {low:.1f}-{high:.1f} % (mean {mean:.1f} %)"
        if self.border and self.border["max"] > 0:
            text += f", border up to {100 * self.border['max']:.1f} %"
        if self.filled and self.filled["max"] > 0:
            text += (f", filled from other frames up to {100 * self.filled['max']:.1f} % (mean "
                     f"{100 * self.filled['mean']:.1f} %)")
        return text
