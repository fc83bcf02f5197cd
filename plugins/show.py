"""Compensator ``show``: the analysis drawn on the frames, like vid.stab's ``show=1``.

Each matched feature is drawn where it is in this frame, with a line to where it was in the
previous one: green if it carried the frame's motion estimate (the cluster the motion model
trusted), red if it was left out (local motion, a mismatch), its dot the larger the more trust
it has earned. By default the frames are the input's, unstabilized, as vid.stab draws them;
``warp: true`` draws on the stabilized output instead.
"""

from __future__ import annotations

import cv2
import numpy as np

from stabflow import Picture, Property, Transform, hookimpl
from stabflow_plugins.warp import WarpCompensator

# (Y, Cb, Cr) of the two colours in limited-range BT.601; (B, G, R) for packed pictures.
USED_YUV, LEFT_OUT_YUV = (145, 54, 34), (81, 90, 240)
USED_BGR, LEFT_OUT_BGR = (0, 200, 0), (0, 0, 230)


class ShowCompensator(WarpCompensator):
    """Draws each frame's matches (green: used by the estimate; red: left out; size: trust)."""

    name = "show"
    description = ("Draws each frame's matched features and their motion (green: used by the "
                   "estimate, red: left out, size: trust), like vid.stab's show=1; on the input, "
                   "or on the stabilized output with warp: true.")
    properties = WarpCompensator.properties + (
        Property("warp", bool, False, "false: draw on the input as it is (vid.stab's show); "
                 "true: draw on the stabilized output (the features moved with it)"),
    )
    example = "stages:\n  compensator: {name: show}"

    def __init__(self, **props):
        super().__init__(**props)
        self._drawn: dict[int, tuple] = {}  # frame index -> (previous, current, used, trust)
        self._frame = 0

    def observe(self, step) -> None:
        matches, estimate = step.matches, step.estimate
        used = estimate.used if estimate is not None else np.zeros(len(matches), bool)
        self._drawn[step.index] = (matches.prev_xy.astype(np.float32),
                                   matches.curr_xy.astype(np.float32), used.copy(),
                                   matches.trust.astype(np.float32))

    def compensate(self, picture: Picture, warp: Transform) -> Picture:
        index = self._frame
        self._frame += 1
        drawn = self._drawn.pop(index, None)
        if self.props["warp"]:
            picture = super().compensate(picture, warp)
        else:
            picture = Picture([plane.copy() for plane in picture.planes], picture.scales,
                              picture.width, picture.height, picture.black, picture.depth)
        if drawn is None:
            return picture
        previous, current, used, trust = drawn
        if self.props["warp"]:  # where the features are shown in the output
            mapping = warp.inverse
            previous, current = mapping(previous), mapping(current)
        _draw(picture, previous, current, used, trust)
        return picture


def _draw(picture: Picture, previous, current, used, trust) -> None:
    """Lines from previous to current positions and dots at the current ones, on every plane
    at its own scale (centre-origin points to each plane's pixels)."""
    radius = 1.0 + np.clip(np.log1p(np.maximum(trust, 0.0)), 0.0, 3.0)
    planar = len(picture.planes) == 3 and picture.planes[0].ndim == 2
    for plane_index, (plane, (sx, sy)) in enumerate(zip(picture.planes, picture.scales)):
        top = 255 << (picture.depth - 8) if picture.depth > 8 else 255
        centre = np.array([(picture.width - 1) / 2.0, (picture.height - 1) / 2.0])
        scale = np.array([sx, sy])
        for points_from, points_to, good, size in zip(previous, current, used, radius):
            if planar:
                value = (USED_YUV if good else LEFT_OUT_YUV)[plane_index] * top / 255
            elif plane.ndim == 3:
                value = tuple(v * top / 255 for v in (USED_BGR if good else LEFT_OUT_BGR))
            else:
                value = top if good else 0
            start = tuple(int(v) for v in np.round((points_from + centre) * scale))
            end = tuple(int(v) for v in np.round((points_to + centre) * scale))
            cv2.line(plane, start, end, value, 1, cv2.LINE_AA)
            cv2.circle(plane, end, max(1, int(round(size * min(sx, sy)))), value, -1,
                       cv2.LINE_AA)


@hookimpl
def stabflow_register_stages(registry):
    registry.register(ShowCompensator)
