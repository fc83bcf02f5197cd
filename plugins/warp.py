"""Compensator ``warp``: equation (9) at full resolution, one ``cv2.warpAffine`` per plane."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np

from stabflow import Compensator, Picture, Property, Transform, hookimpl

INTERPOLATIONS = {"nearest": cv2.INTER_NEAREST, "linear": cv2.INTER_LINEAR,
                  "cubic": cv2.INTER_CUBIC, "lanczos": cv2.INTER_LANCZOS4}
# ``keep`` starts like ``replicate``: the first frame has no previous output to keep.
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
        keep = self.props["border"] == "keep" and self._previous is not None
        planes = []
        for index, (plane, (sx, sy), level) in enumerate(
                zip(picture.planes, picture.scales, picture.black)):
            matrix = warp.to_pixels(picture.width, picture.height, sx, sy)
            size = (plane.shape[1], plane.shape[0])
            if keep:
                # Transparent borders leave the destination as it was: the previous output.
                kept = self._previous.planes[index].copy()
                planes.append(cv2.warpAffine(plane, matrix, size, dst=kept, flags=flags,
                                             borderMode=cv2.BORDER_TRANSPARENT))
            else:
                fill = (level,) * (plane.shape[2] if plane.ndim == 3 else 1)
                planes.append(cv2.warpAffine(plane, matrix, size, flags=flags,
                                             borderMode=BORDERS[self.props["border"]],
                                             borderValue=fill))
        output = dataclasses.replace(picture, planes=planes)
        if self.props["border"] == "keep":
            self._previous = output
        return output


@hookimpl
def stabflow_register_stages(registry):
    registry.register(WarpCompensator)
