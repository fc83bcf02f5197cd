"""Shared by the ``test_chain_*`` tests: the product's own analysis step on synthetic frames."""

from __future__ import annotations

import numpy as np

from fractions import Fraction

from stabflow import Analysis, Chain, VideoStream
from stabflow.synthetic import SyntheticClip, make_proxy
from stabflow_plugins.fuzzy import FuzzyClusterer
from stabflow_plugins.rigid import RigidMotion
from stabflow_plugins.sift import SiftFeatures


def track(features, proxy):
    """One frame through a feature backend on its own: detect, then match."""
    return features.match(proxy, features.detect(proxy))


def default_analysis(seed: int = 0, exclude=None) -> Analysis:
    """The default chain's analysis stages, built on their own."""
    return Analysis(SiftFeatures(), FuzzyClusterer(seed=seed), RigidMotion(), exclude=exclude)


def started(analysis: Analysis, stream: VideoStream) -> Analysis:
    """``analysis`` with its stages started for ``stream``, as a run starts them."""
    Chain({"features": analysis.features, "clusterer": analysis.clusterer,
           "motion": analysis.motion}).start(stream)
    return analysis


def analyse(clip: SyntheticClip | None, proxy_width: int | None = None, frames=None, seed: int = 0,
            analysis: Analysis | None = None):
    """Per frame after the first: (Matches, MotionEstimate); and the accumulated path, (N, 3).
    ``analysis`` defaults to the default chain's (:func:`default_analysis`); its stages are
    started for the clip's stream first."""
    if clip is None:  # frames of their own: a stream of their size at 25 fps
        frames = list(frames)
        height, width = frames[0].shape[:2]
        stream = VideoStream(width, height, Fraction(25), Fraction(1, 25), "gray", len(frames))
    else:
        stream = clip.stream()
    analysis = started(analysis or default_analysis(seed), stream)
    frames = clip.frames() if frames is None else frames
    results, path = [], []
    for index, frame in enumerate(frames):
        step = analysis.step(make_proxy(frame, proxy_width or clip.width, index))
        if step.estimate is not None:
            results.append((step.matches, step.estimate))
        path.append(step.pose.vector)
    return results, np.array(path)


def on_objects(clip: SyntheticClip, index: int, points: np.ndarray) -> np.ndarray:
    """(N,) bool: which centre-origin points of frame ``index`` lie on a moving object."""
    mask = clip.object_mask(index)
    pixels = np.round(points + [(clip.width - 1) / 2.0, (clip.height - 1) / 2.0]).astype(int)
    pixels = np.clip(pixels, 0, [clip.width - 1, clip.height - 1])
    return mask[pixels[:, 1], pixels[:, 0]]


def zoom_envelope(needed, budget: float, rate: float):
    """The adaptive zoom as defined over a whole clip, the reference the streamed one is held
    to: the least sequence at or above the needs (capped at the zoom that crops ``budget``)
    whose relative change between frames is at most ``rate``, from a forward and a backward
    pass of ``z[t] = max(z[t], z[t∓1] (1 - rate))`` on the log, rounded up one float32 step."""
    import numpy as np

    zooms = np.minimum(np.asarray(needed, np.float32), np.float32(1.0 / (1.0 - budget)))
    step = -np.log1p(-min(rate, 0.999))
    log = np.log(zooms)
    for t in range(1, len(log)):
        log[t] = max(log[t], log[t - 1] - step)
    for t in range(len(log) - 2, -1, -1):
        log[t] = max(log[t], log[t + 1] - step)
    return np.nextafter(np.exp(log), np.float32(np.inf))
