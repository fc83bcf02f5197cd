"""A complete third-party smoother plugin: a centred moving average of the camera path.

Load it from a pipeline (``plugins: [./moving_average.py]``) or the CLI
(``stabflow run -p examples/moving_average.py --set smoother=moving-average``), or publish it in
a package with an entry point in the ``stabflow`` group. The class declares its name, kind,
description and properties once: that is enough for YAML validation, ``--set``,
``stabflow inspect moving-average`` and the docs.
"""

from collections import deque

import numpy as np

import stabflow


class MovingAverage(stabflow.Smoother):
    name = "moving-average"
    description = "Centred moving average of the camera path over 2*radius+1 frames."
    properties = (
        stabflow.Property("radius", int, 15, "frames averaged on each side", minimum=1,
                          maximum=1000),
    )
    example = "stages:\n  smoother: {name: moving-average, radius: 15}"

    def __init__(self, **props):
        super().__init__(**props)
        self.radius = self.props["radius"]
        # The runner holds back this many frames, so a pose can be averaged with its future.
        self.lookahead = self.radius
        self.window: deque = deque(maxlen=2 * self.radius + 1)
        self.pushed = 0
        self.released = 0

    def push(self, pose, reliable=True):
        self.window.append(np.asarray(pose, dtype=float))
        self.pushed += 1
        return [self._release()] if self.pushed > self.radius else []

    def finish(self):
        return [self._release() for _ in range(self.pushed - self.released)]

    def _release(self):
        """The average around the oldest pose not yet released, clipped at the clip's ends."""
        first = self.pushed - len(self.window)  # frame index of window[0]
        centre = self.released
        low, high = max(first, centre - self.radius), min(self.pushed, centre + self.radius + 1)
        self.released += 1
        return np.mean([self.window[i - first] for i in range(low, high)], axis=0)


@stabflow.hookimpl
def stabflow_register_stages(registry):
    registry.register(MovingAverage)
