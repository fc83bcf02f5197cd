"""``stabflow plot``: a motion's camera path over time, measured and smoothed (as the paper's
Figure 4: x, y and roll), and the crop each frame needs to show no border."""

from __future__ import annotations

from fractions import Fraction
from pathlib import Path

import numpy as np

from .errors import UsageError
from .geometry import needed_zoom
from .motion import Motion
from .engine.chain import Chain
from .media import VideoStream


def smoother_chain(motion: Motion, pipeline) -> Chain:
    """The pipeline's smoother, started for the stream the motion was measured on."""
    chain = Chain.from_pipeline(pipeline, kinds=("smoother",), transform=motion.kind)
    chain.start(VideoStream(motion.width, motion.height, motion.fps,
                            motion.time_base or Fraction(1, 1000), "yuv420p",
                            frames=len(motion)))
    return chain


def smoothed(motion: Motion, pipeline) -> np.ndarray:
    """The desired path the pipeline's smoother makes of the motion's path, as a run would."""
    return smoother_chain(motion, pipeline).smooth_path(motion.path(), motion.reliable())


def plot(motion: Motion, pipeline, output: Path) -> None:
    """Write the figure to ``output`` (its format from the suffix: png, svg, pdf)."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise UsageError("stabflow plot needs matplotlib: pip install 'stabflow[plot]'") from None
    path = motion.path()
    chain = smoother_chain(motion, pipeline)
    desired = chain.smooth_path(path, motion.reliable())
    kind = motion.kind
    warps = np.stack([chain.warp(p, d).params for p, d in zip(path, desired)])
    crop = 1.0 - 1.0 / needed_zoom(warps, motion.width, motion.height)
    seconds = np.arange(len(path)) * (1.0 / float(motion.fps) if motion.fps else 1.0)
    unit = "s" if motion.fps else "frame"
    shown = [(i, c) for i, c in enumerate(kind.components) if c in ("x", "y", "theta")]
    figure, axes = plt.subplots(len(shown) + 1, 1, sharex=True,
                                figsize=(8, 2.0 * (len(shown) + 1)), constrained_layout=True)
    for axis, (index, name) in zip(axes, shown):
        scale, label = (np.degrees(1.0), "roll (°)") if name == "theta" else (1.0, f"{name} (px)")
        axis.plot(seconds, path[:, index] * scale, lw=0.8, label="measured")
        axis.plot(seconds, desired[:, index] * scale, lw=1.4, label="smoothed")
        axis.set_ylabel(label)
        axis.grid(alpha=0.3)
    axes[0].legend(loc="best", fontsize="small")
    axes[-1].plot(seconds, 100 * crop, lw=1.0, color="tab:red")
    axes[-1].set_ylabel("crop needed (%)")
    axes[-1].set_xlabel(f"time ({unit})")
    axes[-1].grid(alpha=0.3)
    axes[0].set_title(f"camera path: {len(path)} frames, {kind.kind}, "
                      f"{pipeline.config.stages['smoother'].info.name} smoother")
    figure.savefig(output, dpi=110)
    plt.close(figure)
