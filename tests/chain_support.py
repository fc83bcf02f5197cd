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
