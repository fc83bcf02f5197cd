"""Fills: what the output shows where the compensated frame does not reach (``stages.fill``).

``black``, ``replicate``, ``reflect``, ``keep`` and ``blur`` work on the frame alone (``keep``:
the previous output, vid.stab's ``crop=keep``); ``mosaic`` takes the uncovered pixels from the
input frames around it in time, each warped into this output by its own camera pose
(Matsushita et al. 2006's mosaicing, as OpenCV's videostab does before motion inpainting), so
a full-frame output (``framing: none``) shows the scene there instead of a guess.
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np

from stabflow import Around, Fill, Picture, Property, Transform, hookimpl
from stabflow.bus import StageData
from stabflow.filling import blurred, covered_in, plane_mask, resampled


class BlackFill(Fill):
    name = "black"
    description = "Each plane's black level where the frame does not reach."

    def fill(self, picture: Picture, around: Around) -> Picture:
        return _filled(picture, lambda index, plane: picture.black[index])


class ReplicateFill(Fill):
    name = "replicate"
    description = "The frame's edge pixels stretched outwards (as the warp leaves them)."

    def fill(self, picture: Picture, around: Around) -> Picture:
        return dataclasses.replace(picture, uncovered=None)


class ReflectFill(Fill):
    name = "reflect"
    description = "The frame mirrored at its edges."

    def fill(self, picture: Picture, around: Around) -> Picture:
        def mirrored(index, plane):
            return resampled(around.picture, index, around.shown, picture.scales[index],
                             (0, 0, plane.shape[1], plane.shape[0]), border=cv2.BORDER_REFLECT)

        return _filled(picture, mirrored)


class KeepFill(Fill):
    name = "keep"
    description = ("The previous output frame where this one does not reach (vid.stab's "
                   "crop=keep); the first frame's edge stretched.")

    def __init__(self, **props):
        super().__init__(**props)
        self._previous: Picture | None = None

    def fill(self, picture: Picture, around: Around) -> Picture:
        previous = self._previous
        if picture.uncovered is not None and previous is not None and around.index > 0:
            self.post(StageData("fill", around.index, {"filled": float(picture.uncovered.mean())}))
            picture = _filled(picture, lambda index, plane: previous.planes[index])
        self._previous = dataclasses.replace(picture, uncovered=None)
        return self._previous


class BlurFill(Fill):
    name = "blur"
    description = "A blurred copy of the frame's stretched edge."

    def fill(self, picture: Picture, around: Around) -> Picture:
        return _filled(picture, lambda index, plane: blurred(plane))


class MosaicFill(Fill):
    """Each uncovered pixel from the nearest input frames in time, past and future, that show
    it: every neighbour warped into this output by ``to_neighbour`` (its pose against this
    frame's), its exposure matched by a gain measured where it overlaps this frame along the
    seam, and used only in the tiles where it agrees with this frame there (a moving object, a
    parallax step or a misfit shows as disagreement). Up to ``samples`` neighbours vote per
    pixel and the median is kept, so a moving object seen by one of them is not pasted in.
    Seams are feathered over ``feather`` of the short side; what no neighbour shows gets the
    blur fill. The window ends at a scene cut or an unreliable frame (the runner's
    :class:`~stabflow.Around` holds only frames on the same path)."""

    name = "mosaic"
    description = ("The uncovered pixels from the neighbouring input frames (past and future, "
                   "within `window` seconds), warped by their camera poses, exposure-matched, "
                   "used only where they agree with the frame along the seam, median of "
                   "`samples`, seams feathered; what none shows is blurred.")
    properties = (
        Property("window", float, 1.0, "seconds on each side of a frame its neighbours are "
                 "taken from (held in memory, within analysis.memory)", minimum=0.0,
                 exclusive_minimum=True, maximum=10.0),
        Property("samples", int, 7, "neighbours whose values are compared per pixel (the "
                 "median is kept; 1: the nearest)", minimum=1, maximum=9),
        Property("tolerance", float, 10.0, "largest mean difference (8-bit luma levels) "
                 "between a neighbour and the frame along the seam, per tile, for the "
                 "neighbour to be used there", minimum=0.0, exclusive_minimum=True),
        Property("feather", float, 0.02, "width of the blend across a seam, as a share of the "
                 "short side", minimum=0.0, maximum=0.2),
    )
    example = ("stages:\n  compensator: {name: warp, framing: none}\n"
               "  fill: {name: mosaic, window: 1.0}")

    def start(self, caps) -> None:
        super().start(caps)
        self.window = max(1, round(self.props["window"] / caps.video.seconds_per_frame))

    def fill(self, picture: Picture, around: Around) -> Picture:
        mask = picture.uncovered
        if mask is None:
            return picture
        height, width = mask.shape
        short = min(width, height)
        feather = int(round(self.props["feather"] * short))
        seam = max(2, short // 50)  # the overlap band compared with the frame
        tile = max(8, short // 16)
        block = max(16, short // 24)  # boxes: the region's cover, a few pixels thicker
        tolerance = self.props["tolerance"] * float(1 << (picture.depth - 8))  # 8-bit levels
        region, distance = _near(mask, max(feather, seam), block)
        luma = picture.planes[0]
        black = float(picture.black[0])
        stacks = [_Stack(picture, box, region, mask, self.props["samples"])
                  for box in _boxes(region, block)]
        # A box stops looking after this many neighbours in a row gave it nothing: what they
        # did not show, the farther ones seldom do.
        patience = 2 * self.props["samples"]
        for neighbour in around.neighbours:
            looking = [stack for stack in stacks if stack.idle < patience and stack.open.any()]
            if not looking:
                break
            to_neighbour = around.to_neighbour(neighbour)
            for stack in looking:
                stack.idle += 1
                x0, y0, x1, y1 = box = stack.box
                covered = covered_in(to_neighbour, width, height, box)
                wanted = stack.open & covered
                if not wanted.any():
                    continue
                seen = resampled(neighbour.picture, 0, to_neighbour, picture.scales[0],
                                 box).astype(np.float32)
                here = luma[y0:y1, x0:x1].astype(np.float32)
                overlap = stack.band & covered
                gain = _gain(here[overlap] - black, seen[overlap] - black)
                seen = (seen - black) * gain + black
                used = wanted & stack.agreement(np.abs(here - seen), overlap, tile, tolerance)
                if used.any():
                    stack.add(neighbour.picture, to_neighbour, used, seen, gain)
                    stack.idle = 0
        planes = [plane.copy() for plane in picture.planes]
        for stack in stacks:
            stack.compose(planes, mask, distance, feather)
        filled = sum(np.count_nonzero(stack.voted_uncovered(mask)) for stack in stacks)
        self.post(StageData("fill", around.index, {"filled": filled / float(mask.size)}))
        return dataclasses.replace(picture, planes=planes, uncovered=None)


class _Stack:
    """For one box of the region to fill: up to ``samples`` values per pixel of every plane,
    nearest neighbour first, and how many each pixel has."""

    def __init__(self, picture: Picture, box, region: np.ndarray, mask: np.ndarray,
                 samples: int):
        self.picture, self.box, self.samples = picture, box, samples
        self.idle = 0  # neighbours in a row that gave it nothing
        x0, y0, x1, y1 = box
        inside = region[y0:y1, x0:x1]
        self.open = inside.copy()  # luma pixels of the region with room for another sample
        self.band = inside & ~mask[y0:y1, x0:x1]  # the covered ones: the seam's band
        # Each pixel's nearest band pixel (flat, in the box): a neighbour's verdict there
        # holds for it, so what is taken follows the seam, not a grid.
        if self.band.any():
            _, labels = cv2.distanceTransformWithLabels((~self.band).astype(np.uint8),
                                                        cv2.DIST_L2, 3,
                                                        labelType=cv2.DIST_LABEL_PIXEL)
            self.nearest = np.flatnonzero(self.band)[labels - 1]
            rows, cols = np.flatnonzero(self.band.any(axis=1)), np.flatnonzero(self.band.any(axis=0))
            self.seam = (slice(rows[0], rows[-1] + 1), slice(cols[0], cols[-1] + 1))
        else:
            self.nearest = None
        self.boxes, self.counts, self.values = [], [], []
        for index, plane in enumerate(picture.planes):
            sx, sy = picture.scales[index]
            pbox = box if index == 0 else (
                int(x0 * sx), int(y0 * sy), min(int(np.ceil(x1 * sx)), plane.shape[1]),
                min(int(np.ceil(y1 * sy)), plane.shape[0]))
            shape = (pbox[3] - pbox[1], pbox[2] - pbox[0])
            self.boxes.append(pbox)
            self.counts.append(np.zeros(shape, np.uint8))
            self.values.append(np.full((samples, *shape, *plane.shape[2:]), np.nan, np.float32))
        # RGB (every plane's black the same): each plane carries brightness, so each gets the
        # gain; YUV: luma only.
        self.rgb = len(set(picture.black)) == 1

    def add(self, source: Picture, to_source: Transform, used, luma, gain) -> None:
        """``source``'s values where ``used`` (luma pixels of the box); ``luma`` is its luma
        there already, gain applied."""
        self._put(0, luma, used)
        for index in range(1, len(self.picture.planes)):
            pbox = self.boxes[index]
            values = resampled(source, index, to_source, self.picture.scales[index],
                               pbox).astype(np.float32)
            if self.rgb:
                level = float(self.picture.black[index])
                values = (values - level) * gain + level
            where = cv2.resize(used.astype(np.uint8), (pbox[2] - pbox[0], pbox[3] - pbox[1]),
                               interpolation=cv2.INTER_NEAREST) > 0
            self._put(index, values, where)
        self.open &= self.counts[0] < self.samples

    def _put(self, index, values, where) -> None:
        counts = self.counts[index]
        ys, xs = np.nonzero(where & (counts < self.samples))
        self.values[index][counts[ys, xs], ys, xs] = values[ys, xs]
        counts[ys, xs] += 1

    def median(self, index: int) -> np.ndarray:
        """Per pixel of the box: the median of its samples where it has three or more, else
        the nearest neighbour's; NaN where none voted."""
        values, count = self.values[index], self.counts[index]
        several = count >= 3
        if self.samples < 3 or not several.any():
            return values[0]
        ordered = np.sort(values[:, several], axis=0)  # NaN sorts last: the samples come first
        picked = count[several].astype(np.intp).reshape(1, -1, *[1] * (values.ndim - 3))
        low = np.take_along_axis(ordered, (picked - 1) // 2, axis=0)[0]
        high = np.take_along_axis(ordered, picked // 2, axis=0)[0]
        median = values[0].copy()
        median[several] = (low + high) / 2
        return median

    def compose(self, planes, mask, distance, feather) -> None:
        """Into ``planes`` (the output, in place): the median where the box has samples, the
        blur fill where it has none, blended across the seam (the frame weighs more the
        farther from it: ``distance`` in luma pixels from the uncovered pixels)."""
        for index, plane in enumerate(planes):
            x0, y0, x1, y1 = self.boxes[index]
            if index == 0:
                uncovered, away = mask[y0:y1, x0:x1], distance[y0:y1, x0:x1]
            else:
                lx0, ly0, lx1, ly1 = self.box
                size = (x1 - x0, y1 - y0)
                uncovered = cv2.resize(mask[ly0:ly1, lx0:lx1].astype(np.uint8), size,
                                       interpolation=cv2.INTER_AREA) > 0
                away = cv2.resize(distance[ly0:ly1, lx0:lx1], size,
                                  interpolation=cv2.INTER_NEAREST)
            current = plane[y0:y1, x0:x1].astype(np.float32)
            voted = self.counts[index] > 0
            # Where no neighbour gave a value, the blur fill; its edge with the values the
            # neighbours gave is blended over the feather too (no hard-edged patches).
            share = voted.astype(np.float32)
            unfilled = uncovered & ~voted
            if unfilled.any():
                margin = 8  # the blur sees the frame around the box
                bx0, by0 = max(0, x0 - margin), max(0, y0 - margin)
                around = blurred(plane[by0:y1 + margin, bx0:x1 + margin])
                soft = around[y0 - by0:y1 - by0, x0 - bx0:x1 - bx0].astype(np.float32)
                current[uncovered] = soft[uncovered]
                if feather:
                    share = np.minimum(share, cv2.GaussianBlur(share, (0, 0), feather / 2))
            reach = np.clip(away / feather, 0.0, 1.0) if feather else np.ones_like(away)
            weight = np.where(uncovered, 1.0 - share, 0.5 + 0.5 * reach).astype(np.float32)
            if current.ndim == 3:
                weight, voted = weight[..., None], voted[..., None]
            mixed = np.where(voted, weight * current + (1 - weight) *
                             np.nan_to_num(self.median(index)), current)
            plane[y0:y1, x0:x1] = np.clip(np.rint(mixed), 0, (1 << self.picture.depth) - 1)

    def agreement(self, difference: np.ndarray, overlap: np.ndarray, span: int,
                  tolerance: float) -> np.ndarray:
        """Where a neighbour may be used: its mean difference from the frame on their overlap
        along the seam, over ``span`` pixels around each band pixel, within ``tolerance``, as
        found at each pixel's nearest band pixel; where the seam shows nothing of it, it
        agrees."""
        if self.nearest is None:
            return np.ones(difference.shape, bool)
        # Only the band's own rectangle is filtered: the verdicts are read at band pixels.
        weight = overlap[self.seam].astype(np.float32)
        summed = cv2.boxFilter(difference[self.seam] * weight, -1, (span, span),
                               normalize=False)
        counted = cv2.boxFilter(weight, -1, (span, span), normalize=False)
        bad = np.zeros(difference.shape, bool)
        bad[self.seam] = (counted >= max(4, span // 2)) & (summed > tolerance * counted)
        return ~bad.ravel()[self.nearest]

    def voted_uncovered(self, mask: np.ndarray) -> np.ndarray:
        """The uncovered luma pixels of the box that got a value from another frame."""
        x0, y0, x1, y1 = self.box
        return (self.counts[0] > 0) & mask[y0:y1, x0:x1]


def _near(mask: np.ndarray, reach: int, block: int) -> tuple[np.ndarray, np.ndarray]:
    """The pixels within ``reach`` of the uncovered ones (those included), and each one's
    distance to them (luma pixels; inf beyond): measured only in boxes around the uncovered
    pixels, so the cost follows the border, not the frame."""
    height, width = mask.shape
    region = np.zeros(mask.shape, bool)
    distance = np.full(mask.shape, np.inf, np.float32)
    for x0, y0, x1, y1 in _boxes(mask, block):
        x0, y0 = max(0, x0 - reach), max(0, y0 - reach)
        x1, y1 = min(width, x1 + reach), min(height, y1 + reach)
        near = cv2.distanceTransform((~mask[y0:y1, x0:x1]).astype(np.uint8), cv2.DIST_L2, 3)
        np.minimum(distance[y0:y1, x0:x1], near, out=distance[y0:y1, x0:x1])
        region[y0:y1, x0:x1] |= near <= reach
    return region, distance


def _boxes(region: np.ndarray, block: int) -> list[tuple[int, int, int, int]]:
    """At most four disjoint rectangles (x0, y0, x1, y1) covering ``region``, one per side of
    the frame: on a grid of ``block`` pixels each cell of the region goes to its nearest edge;
    the top and bottom strips span the width, the left and right ones the rows between."""
    height, width = region.shape
    rows, cols = -(-height // block), -(-width // block)
    cells = _cells(region, block).any(axis=(1, 3))
    r, c = np.nonzero(cells)
    if not len(r):
        return []
    to_top, to_bottom, to_left, to_right = r, rows - 1 - r, c, cols - 1 - c
    vertical = np.minimum(to_top, to_bottom) <= np.minimum(to_left, to_right)
    top = vertical & (to_top <= to_bottom)
    bottom = vertical & ~top
    t = int(r[top].max()) + 1 if top.any() else 0
    b = int(r[bottom].min()) if bottom.any() else rows
    side = ~vertical & (r >= t) & (r < b)
    left, right = side & (to_left <= to_right), side & (to_left > to_right)
    l_ = int(c[left].max()) + 1 if left.any() else 0
    r_ = int(c[right].min()) if right.any() else cols
    boxes = [(0, 0, cols, t), (0, b, cols, rows), (0, t, l_, b), (r_, t, cols, b)]
    found = []
    for x0, y0, x1, y1 in boxes:
        if x1 > x0 and y1 > y0 and cells[y0:y1, x0:x1].any():
            found.append((x0 * block, y0 * block, min(x1 * block, width),
                          min(y1 * block, height)))
    return found


def _cells(image: np.ndarray, size: int) -> np.ndarray:
    """``image`` (2-D) zero-padded to whole ``size`` cells, as (rows, size, cols, size)."""
    height, width = image.shape
    rows, cols = -(-height // size), -(-width // size)
    padded = np.zeros((rows * size, cols * size), image.dtype)
    padded[:height, :width] = image
    return padded.reshape(rows, size, cols, size)


def _gain(here: np.ndarray, seen: np.ndarray) -> float:
    """The exposure ratio of the frame to the neighbour on their overlap (1 without one)."""
    if here.size < 16:
        return 1.0
    denominator = float(seen.mean())
    if denominator <= 1.0:
        return 1.0
    return float(np.clip(here.mean() / denominator, 0.7, 1.4))


def _disc(radius: int) -> np.ndarray:
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))


def _filled(picture: Picture, value) -> Picture:
    """``picture`` with each plane's uncovered pixels given ``value(index, plane)`` (an array
    of the plane's shape, or one sample value), the rest as they are; as it is when nothing is
    uncovered."""
    if picture.uncovered is None:
        return picture
    planes = [np.where(_along(plane_mask(picture.uncovered, plane), plane), value(index, plane),
                       plane).astype(plane.dtype, copy=False)
              for index, plane in enumerate(picture.planes)]
    return dataclasses.replace(picture, planes=planes, uncovered=None)


def _along(mask: np.ndarray, plane: np.ndarray) -> np.ndarray:
    """``mask`` broadcast over a plane's channels."""
    return mask[..., None] if plane.ndim == 3 else mask


@hookimpl
def stabflow_register_stages(registry):
    for fill in (BlackFill, ReplicateFill, ReflectFill, KeepFill, BlurFill, MosaicFill):
        registry.register(fill)
