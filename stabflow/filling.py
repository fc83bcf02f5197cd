"""What fills build on: where a compensated picture shows no input, that mask at a plane's size,
a blurred copy, and an input resampled into the output by a map (:class:`~stabflow.Fill`).

Masks are ``(height, width)`` bool arrays, True where the output shows no input; maps follow
:mod:`stabflow.geometry` (the output at p shows the input at ``map(p)``).
"""

from __future__ import annotations

import cv2
import numpy as np

from .geometry import Transform
from .media import Picture


def _outline(to_input: Transform, width: int, height: int, scale: float = 1.0) -> np.ndarray:
    """The input frame's corners (pixel centres) in the output's pixels (of a plane at
    ``scale`` of the frame)."""
    matrix = to_input.to_pixels(width, height, scale, scale)
    right, bottom = (width - 1) * scale, (height - 1) * scale
    corners = np.array([[0, 0], [right, 0], [right, bottom], [0, bottom]], float)
    return cv2.perspectiveTransform(corners[None], np.linalg.inv(matrix))[0]


def covered_in(to_input: Transform, width: int, height: int,
               box: tuple[int, int, int, int], scale: float = 1.0) -> np.ndarray:
    """Within ``box`` (x0, y0, x1, y1) of the output (a ``width`` x ``height`` frame, in the
    pixels of a plane at ``scale`` of it): where ``to_input`` lands inside the input frame, as
    a bool array of the box's size."""
    x0, y0, x1, y1 = box
    covered = np.zeros((y1 - y0, x1 - x0), np.uint8)
    outline = _outline(to_input, width, height, scale)
    vertices = np.round((outline - [x0, y0]) * 16).astype(np.int32)
    cv2.fillConvexPoly(covered, vertices, 1, lineType=cv2.LINE_8, shift=4)  # 4 fractional bits
    return covered > 0


def uncovered_mask(to_input: Transform, width: int, height: int) -> np.ndarray | None:
    """The output pixels whose source (``to_input``) lies outside the input frame, as a
    ``(height, width)`` bool mask; None where every pixel is covered. Only the strips along the
    edges that the input's outline leaves bare are rasterised (the outline as a polygon)."""
    forward = np.linalg.inv(to_input.to_pixels(width, height))
    outline = _outline(to_input, width, height)
    (tlx, tly), (trx, try_), (brx, bry), (blx, bly) = outline
    top, bottom = np.clip([np.ceil(max(tly, try_)), np.floor(min(bly, bry))], 0, height)
    left, right = np.clip([np.ceil(max(tlx, blx)), np.floor(min(trx, brx))], 0, width)
    mask = np.zeros((height, width), bool)
    # Below 45° of rotation the outline's edges keep their sides, so everything inside those
    # bounds is covered; otherwise look at the whole frame.
    if abs(np.arctan2(forward[1, 0], forward[0, 0])) < np.pi / 4 and top < bottom and \
            left < right:
        top, bottom, left, right = int(top), int(bottom), int(left), int(right)
        strips = [(0, top, 0, width), (bottom, height, 0, width),
                  (top, bottom, 0, left), (top, bottom, right, width)]
    else:
        strips = [(0, height, 0, width)]
    for y0, y1, x0, x1 in strips:
        if y1 > y0 and x1 > x0:
            mask[y0:y1, x0:x1] = ~covered_in(to_input, width, height, (x0, y0, x1, y1))
    return mask if mask.any() else None


def plane_mask(mask: np.ndarray, plane: np.ndarray) -> np.ndarray:
    """``mask`` (frame size) at ``plane``'s size: a chroma plane's pixel is uncovered where any
    luma pixel it spans is."""
    height, width = plane.shape[:2]
    if mask.shape == (height, width):
        return mask
    small = cv2.resize(mask.astype(np.uint8), (width, height), interpolation=cv2.INTER_AREA)
    return small > 0


def blurred(plane: np.ndarray) -> np.ndarray:
    """A strongly blurred copy (on an eighth-size copy: cheap at any resolution)."""
    height, width = plane.shape[:2]
    small = cv2.resize(plane, (max(1, width // 8), max(1, height // 8)),
                       interpolation=cv2.INTER_AREA)
    small = cv2.GaussianBlur(small, (0, 0), 3)
    return cv2.resize(small, (width, height), interpolation=cv2.INTER_LINEAR)


def resampled(picture: Picture, index: int, to_input: Transform,
              scale: tuple[float, float], box: tuple[int, int, int, int],
              border=cv2.BORDER_REPLICATE, interpolation=cv2.INTER_LINEAR) -> np.ndarray:
    """Plane ``index`` of ``picture`` resampled by ``to_input`` (frame coordinates) into the
    ``box`` (x0, y0, x1, y1) of an output plane at ``scale`` of the frame: the picture may be
    held at a reduced size (its planes' ``scales`` say so)."""
    plane = picture.planes[index]
    sx, sy = picture.scales[index]
    matrix = to_input.to_pixels(picture.width, picture.height, sx, sy)
    if (sx, sy) != tuple(scale):  # output pixels at their scale, not the held plane's
        matrix = matrix @ np.diag([sx / scale[0], sy / scale[1], 1.0])
    x0, y0, x1, y1 = box
    if x0 or y0:
        matrix = matrix @ np.array([[1.0, 0, x0], [0, 1.0, y0], [0, 0, 1.0]])
    flags = interpolation | cv2.WARP_INVERSE_MAP
    if abs(matrix[2, 0]) < 1e-12 and abs(matrix[2, 1]) < 1e-12:
        return cv2.warpAffine(plane, matrix[:2] / matrix[2, 2], (x1 - x0, y1 - y0), flags=flags,
                              borderMode=border)
    return cv2.warpPerspective(plane, matrix, (x1 - x0, y1 - y0), flags=flags,
                               borderMode=border)
