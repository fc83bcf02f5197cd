"""Compensator ``warp``: equation (9) at full resolution, one warp per plane (``cv2.warpAffine``,
or ``cv2.warpPerspective`` for a projective camera path)."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np

from stabflow import Compensator, Picture, Property, Transform, hookimpl

INTERPOLATIONS = {"nearest": cv2.INTER_NEAREST, "linear": cv2.INTER_LINEAR,
                  "cubic": cv2.INTER_CUBIC, "lanczos": cv2.INTER_LANCZOS4}
# ``keep`` warps like ``replicate`` (so interpolation at the edge sees no black), then shows the
# previous output wherever the source point lies outside the input; the first frame has none.
BORDERS = {"black": cv2.BORDER_CONSTANT, "replicate": cv2.BORDER_REPLICATE,
           "reflect": cv2.BORDER_REFLECT, "keep": cv2.BORDER_REPLICATE}


class WarpCompensator(Compensator):
    """Resamples each plane in its own format (no colour conversion): the output at p shows the
    input at ``warp(p / zoom)``, so a zoom above 1 magnifies about the centre and hides borders.
    ``black`` borders use each plane's black level (``Picture.black``, e.g. 16/128 for
    limited-range YUV); ``keep`` fills them from the previous output frame, as vid.stab's
    ``crop=keep`` does, so a still scene stays still up to the frame's edge."""

    name = "warp"
    description = "Rigid warp of every plane (eq. 9) with a choice of interpolation and border."
    properties = (
        Property("interpolation", str, "linear", "resampling filter",
                 choices=tuple(INTERPOLATIONS)),
        Property("border", str, "black", "what fills uncovered areas (keep: the previous output "
                 "frame)", choices=tuple(BORDERS)),
        Property("zoom", float, 1.0, "fixed zoom about the centre", minimum=1.0),
    )
    example = "stages:\n  compensator: {name: warp, interpolation: cubic, zoom: 1.05}"

    def __init__(self, **props):
        super().__init__(**props)
        self._previous: Picture | None = None  # the last output, for border: keep

    def compensate(self, picture: Picture, warp: Transform) -> Picture:
        zoom = self.props["zoom"]
        if zoom != 1.0:
            warp = Transform(warp.params @ np.diag([1.0 / zoom, 1.0 / zoom, 1.0]))
        flags = INTERPOLATIONS[self.props["interpolation"]] | cv2.WARP_INVERSE_MAP
        affine = warp.is_affine
        planes = []
        for index, (plane, (sx, sy), level) in enumerate(
                zip(picture.planes, picture.scales, picture.black)):
            matrix = warp.to_pixels(picture.width, picture.height, sx, sy)
            fill = (level,) * (plane.shape[2] if plane.ndim == 3 else 1)
            resample = cv2.warpAffine if affine else cv2.warpPerspective
            out = resample(plane, matrix[:2] if affine else matrix, (plane.shape[1], plane.shape[0]),
                           flags=flags, borderMode=BORDERS[self.props["border"]], borderValue=fill)
            if self.props["border"] == "keep" and self._previous is not None:
                _keep_uncovered(out, self._previous.planes[index], matrix)
            planes.append(out)
        output = dataclasses.replace(picture, planes=planes)
        if self.props["border"] == "keep":
            self._previous = output
        return output


def _keep_uncovered(out: np.ndarray, previous: np.ndarray, matrix: np.ndarray) -> None:
    """Give the pixels of ``out`` whose source point (``matrix``, 3x3 output -> input pixels) lies
    outside the input the values of ``previous``. Faster than ``BORDER_TRANSPARENT`` (which
    halves warpAffine's speed) because only the strips along the edges that the input's outline
    leaves bare are masked, with the outline filled as a polygon."""
    height, width = out.shape[:2]
    corners = np.array([[0, 0], [width - 1, 0], [width - 1, height - 1], [0, height - 1]], float)
    forward = np.linalg.inv(matrix)
    outline = cv2.perspectiveTransform(corners[None], forward)[0]  # the input's corners, in out
    (tlx, tly), (trx, try_), (brx, bry), (blx, bly) = outline
    top, bottom = np.clip([np.ceil(max(tly, try_)), np.floor(min(bly, bry))], 0, height)
    left, right = np.clip([np.ceil(max(tlx, blx)), np.floor(min(trx, brx))], 0, width)
    # Below 45° of rotation the outline's edges keep their sides, so everything inside those
    # bounds is covered; otherwise mask the whole frame.
    if abs(np.arctan2(forward[1, 0], forward[0, 0])) < np.pi / 4 and top < bottom and \
            left < right:
        top, bottom, left, right = int(top), int(bottom), int(left), int(right)
        strips = [(0, top, 0, width), (bottom, height, 0, width),
                  (top, bottom, 0, left), (top, bottom, right, width)]
    else:
        strips = [(0, height, 0, width)]
    for y0, y1, x0, x1 in strips:
        if y1 <= y0 or x1 <= x0:
            continue
        covered = np.zeros((y1 - y0, x1 - x0), np.uint8)
        vertices = np.round((outline - [x0, y0]) * 16).astype(np.int32)  # 4 fractional bits
        cv2.fillConvexPoly(covered, vertices, 1, lineType=cv2.LINE_8, shift=4)
        bare = covered == 0
        np.copyto(out[y0:y1, x0:x1], previous[y0:y1, x0:x1],
                  where=bare[..., None] if out.ndim == 3 else bare)


@hookimpl
def stabflow_register_stages(registry):
    registry.register(WarpCompensator)
