"""Smoother ``gaussian``: vid.stab's ``smoothing=N``, a Gaussian-weighted moving average.

Each desired pose is the average of the measured ones within ±N frames (N = strength × fps),
weighted by vid.stab's kernel ``exp(-(k / (N/2))²)`` and renormalised where the window runs
past the clip's ends, as vid.stab does. vid.stab's default ``smoothing=15`` is 0.5 s at
30 fps, this smoother's default. Poses from weak or cut frames weigh nothing (the path is held
still through them); a window of nothing but such poses keeps the measured pose.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from stabflow import Property, hookimpl
from stabflow.smoothing import PathSmoother


class GaussianSmoother(PathSmoother):
    """Centred Gaussian average of the path over ±N frames; lookahead N."""

    name = "gaussian"
    description = "Gaussian-weighted moving average of the camera path (vid.stab's smoothing)."
    properties = (
        Property("strength", float, 0.5, "seconds averaged on each side (vid.stab's smoothing, "
                 "in seconds): motion with a period shorter than about 1.9 × strength is "
                 "removed", minimum=0.0, exclusive_minimum=True, maximum=60.0),
    )
    example = "stages:\n  smoother: {name: gaussian, strength: 0.5, max_crop: 0.1}"

    def prepare(self) -> int:
        self._radius = max(1, round(self.frames(self.props["strength"])))
        offsets = np.arange(-self._radius, self._radius + 1)
        self._kernel = np.exp(-(offsets / (self._radius / 2.0)) ** 2)
        size = 2 * self._radius + 1
        self._poses: deque[np.ndarray] = deque(maxlen=size)
        self._trusted: deque[bool] = deque(maxlen=size)
        self._count = 0  # poses pushed
        self._next = 0  # the frame released next
        return self._radius

    def smooth(self, pose: np.ndarray, reliable: bool) -> list[np.ndarray]:
        self._poses.append(pose)
        self._trusted.append(reliable)
        self._count += 1
        return [self._average()] if self._count > self._radius else []

    def smooth_finish(self) -> list[np.ndarray]:
        return [self._average() for _ in range(self._count - self._next)]

    def _average(self) -> np.ndarray:
        """The weighted average around the oldest frame not yet released."""
        first = self._count - len(self._poses)  # frame index of _poses[0]
        centre = self._next
        self._next += 1
        low, high = max(first, centre - self._radius), min(self._count, centre + self._radius + 1)
        poses = np.array([self._poses[i - first] for i in range(low, high)])
        weights = self._kernel[low - centre + self._radius: high - centre + self._radius] * \
            np.array([self._trusted[i - first] for i in range(low, high)])
        if not weights.any():
            return self._poses[centre - first]
        return weights @ poses / weights.sum()


@hookimpl
def stabflow_register_stages(registry):
    registry.register(GaussianSmoother)
