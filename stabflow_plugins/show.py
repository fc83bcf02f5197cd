"""Compensator ``show``: the analysis drawn on the frames, like vid.stab's ``show=1``.

Each matched feature is drawn where it is in this frame, with a line to where it was in the
previous one, in the colour of the cluster the motion model put it in: green for the cluster
that carried the frame's estimate, other colours for the other clusters (local motion: a moving
object, a followed subject), red for a match no cluster held (a mismatch, or one the orientation
clustering left out). A filled dot carried the estimate, a ring was left out; the dot is the
larger the more trust the feature has earned. By default the frames are the input's,
unstabilized, as vid.stab draws them; ``warp: true`` draws on the stabilized output instead.
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np

from stabflow import Picture, Property, Transform, hookimpl
from stabflow.warping import WarpingCompensator

# (B, G, R): the estimate's cluster, no cluster, then the other clusters in turn.
ESTIMATE_BGR, NO_CLUSTER_BGR = (0, 200, 0), (0, 0, 230)
OTHER_BGR = ((0, 160, 255), (255, 200, 0), (230, 0, 230), (0, 230, 230), (255, 80, 0),
             (160, 120, 255))


def _yuv(bgr: tuple) -> tuple:
    """(Y, Cb, Cr) of a (B, G, R) colour in limited-range BT.601."""
    b, g, r = (v / 255.0 for v in bgr)
    return (16 + 65.481 * r + 128.553 * g + 24.966 * b,
            128 - 37.797 * r - 74.203 * g + 112.0 * b,
            128 + 112.0 * r - 93.786 * g - 18.214 * b)


def colours(groups: np.ndarray, used: np.ndarray) -> list[tuple]:
    """(B, G, R) of each match: green for the group holding most of the ``used`` matches,
    red for group -1, the ``OTHER_BGR`` colours in turn for the remaining groups."""
    held = groups[used & (groups >= 0)]
    estimate = int(np.bincount(held).argmax()) if len(held) else None
    others = [g for g in np.unique(groups[groups >= 0]) if g != estimate]
    palette = {g: OTHER_BGR[i % len(OTHER_BGR)] for i, g in enumerate(others)}
    palette[estimate] = ESTIMATE_BGR
    palette[-1] = NO_CLUSTER_BGR
    return [palette[int(g)] for g in groups]


class ShowCompensator(WarpingCompensator):
    """Draws each frame's matches coloured by cluster (green: the estimate's; red: none),
    filled if they carried the estimate, sized by trust."""

    name = "show"
    description = ("Draws each frame's matched features and their motion coloured by cluster "
                   "(green: the one carrying the estimate, other colours: other clusters, red: "
                   "none), filled if used by the estimate, sized by trust, like vid.stab's "
                   "show=1; on the input, or on the stabilized output with warp: true.")
    properties = WarpingCompensator.properties + (
        Property("warp", bool, False, "false: draw on the input as it is (vid.stab's show); "
                 "true: draw on the stabilized output (the features moved with it)"),
    )
    example = "stages:\n  compensator: {name: show}"

    def __init__(self, **props):
        super().__init__(**props)
        # frame index -> (previous, current, used, trust, colours)
        self._drawn: dict[int, tuple] = {}
        self._frame = 0

    def observe(self, step) -> None:
        matches, estimate = step.matches, step.estimate
        n = len(matches)
        used = estimate.used if estimate is not None else np.zeros(n, bool)
        if estimate is not None and estimate.groups is not None:
            groups = estimate.groups
        else:  # a model that does not cluster: the estimate's matches, and the rest
            groups = np.where(used, 0, -1)
        self._drawn[step.index] = (matches.prev_xy.astype(np.float32),
                                   matches.curr_xy.astype(np.float32), used.copy(),
                                   matches.trust.astype(np.float32), colours(groups, used))

    def compensate(self, picture: Picture, warp: Transform) -> Picture:
        index = self._frame
        self._frame += 1
        drawn = self._drawn.pop(index, None)
        if self.props["warp"]:
            picture = super().compensate(picture, warp)
        else:
            picture = dataclasses.replace(picture,
                                          planes=[plane.copy() for plane in picture.planes])
        if drawn is None:
            return picture
        previous, current, used, trust, bgr = drawn
        if self.props["warp"]:  # where the features are shown in the output
            mapping = warp.inverse
            previous, current = mapping(previous), mapping(current)
        _draw(picture, previous, current, used, trust, bgr)
        return picture


def _draw(picture: Picture, previous, current, used, trust, bgr) -> None:
    """Lines from previous to current positions and dots (filled: used) at the current ones
    in each match's (B, G, R) colour, on every plane at its own scale (centre-origin points to
    each plane's pixels)."""
    radius = 1.0 + np.clip(np.log1p(np.maximum(trust, 0.0)), 0.0, 3.0)
    planar = len(picture.planes) == 3 and picture.planes[0].ndim == 2
    top = 255 << (picture.depth - 8) if picture.depth > 8 else 255
    yuv = {colour: tuple(v * top / 255 for v in _yuv(colour)) for colour in set(bgr)}
    centre = np.array([(picture.width - 1) / 2.0, (picture.height - 1) / 2.0])
    for plane_index, (plane, (sx, sy)) in enumerate(zip(picture.planes, picture.scales)):
        scale = np.array([sx, sy])
        for points_from, points_to, good, size, colour in zip(previous, current, used, radius,
                                                               bgr):
            if planar:
                value = yuv[colour][plane_index]
            elif plane.ndim == 3:
                value = tuple(v * top / 255 for v in colour)
            else:
                value = yuv[colour][0]
            start = tuple(int(v) for v in np.round((points_from + centre) * scale))
            end = tuple(int(v) for v in np.round((points_to + centre) * scale))
            cv2.line(plane, start, end, value, 1, cv2.LINE_AA)
            radius_px = max(1, int(round(size * min(sx, sy))))
            cv2.circle(plane, end, radius_px + (0 if good else 1), value, -1 if good else 1,
                       cv2.LINE_AA)


@hookimpl
def stabflow_register_stages(registry):
    registry.register(ShowCompensator)
