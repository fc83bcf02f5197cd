"""Shared by the ``test_chain_*`` tests: the runner's analysis loop, run on stages standalone."""

from __future__ import annotations

import numpy as np

from stabflow.geometry import RigidTransform
from stabflow.synthetic import SyntheticClip, make_proxy
from stabflow_plugins.fuzzy import FuzzyClusterer
from stabflow_plugins.rigid import RigidMotion
from stabflow_plugins.sift import SiftFeatures


def track(features, proxy):
    """One frame through a feature backend, as the runner does: detect, then match."""
    return features.match(proxy, features.detect(proxy))


def analyse(clip: SyntheticClip, proxy_width: int | None = None, frames=None, seed: int = 0):
    """Per frame after the first: (Matches, MotionEstimate); and the accumulated path, (N, 3)."""
    features, clusterer, motion = SiftFeatures(), FuzzyClusterer(seed=seed), RigidMotion()
    frames = clip.frames() if frames is None else frames
    results, path, pose = [], [], RigidTransform()
    for index, frame in enumerate(frames):
        matches = track(features, make_proxy(frame, proxy_width or clip.width, index))
        if index:
            estimate = motion.estimate(matches, clusterer)
            features.reward(matches.ids[estimate.used], clusterer.trust_increment)
            if estimate.status == "cut":
                features.reset()
            pose = estimate.transform @ pose
            results.append((matches, estimate))
        path.append(pose.vector)
    return results, np.array(path)


def on_objects(clip: SyntheticClip, index: int, points: np.ndarray) -> np.ndarray:
    """(N,) bool: which centre-origin points of frame ``index`` lie on a moving object."""
    mask = clip.object_mask(index)
    pixels = np.round(points + [(clip.width - 1) / 2.0, (clip.height - 1) / 2.0]).astype(int)
    pixels = np.clip(pixels, 0, [clip.width - 1, clip.height - 1])
    return mask[pixels[:, 1], pixels[:, 0]]
