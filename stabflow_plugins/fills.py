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
                   "crop=keep); the edge stretched on the first frame and on the first after a "
                   "scene cut or an unreliable motion.")

    def __init__(self, **props):
        super().__init__(**props)
        self._previous: Picture | None = None

    def fill(self, picture: Picture, around: Around) -> Picture:
        previous = self._previous
        if picture.uncovered is not None and previous is not None and around.follows:
            self.post(StageData("fill", around.index, {"filled": float(picture.uncovered.mean())}))
            picture = _filled(picture, lambda index, plane: previous.planes[index])
        self._previous = dataclasses.replace(picture, uncovered=None)
        return self._previous


class BlurFill(Fill):
    name = "blur"
    description = "A blurred copy of the frame's stretched edge."

    def fill(self, picture: Picture, around: Around) -> Picture:
        return _filled(picture, lambda index, plane: blurred(plane))


def _spread(reach: int = 1000) -> frozenset[int]:
    """The distances in frames at which the mosaic reads neighbours: every one up to 6, then
    about 30 % farther each (8, 10, 13, 17, 22, 29, ...): neighbours a frame apart far away
    show nearly the same, and votes spread in time outvote a moving object better."""
    distances, step = [], 1
    while step <= reach:
        distances.append(step)
        step = max(step + 1, round(step * 1.3))
    return frozenset(distances)


SPREAD = _spread()


class MosaicFill(Fill):
    """Each uncovered pixel from the nearest input frames in time, past and future, that show
    it: every neighbour warped into this output by ``to_neighbour`` (its pose against this
    frame's), its exposure matched by a gain measured where it overlaps this frame along the
    seam, and used only in the tiles where it agrees with this frame there (a moving object, a
    parallax step or a misfit shows as disagreement). Up to ``samples`` neighbours vote per
    pixel (three on the covered side of the seam, which is only blended) and the median is
    kept, so a moving object seen by one of them is not pasted in; beyond 6 frames away they
    are read at spread distances (:data:`SPREAD`).
    Seams are feathered over ``feather`` of the short side; what no neighbour shows gets the
    blur fill. The window ends at a scene cut or an unreliable frame (the runner's
    :class:`~stabflow.Around` holds only frames on the same path).

    A frame is worked on at 1/k of its size, k the whole number nearest its short side over
    ``detail`` (1 below 600 pixels at the default, 1/2 at 720p, 1/3 at 1080p, 1/5 at 2160p):
    its neighbours are held at that size (:meth:`hold`) and the border composed there, then
    scaled up into the frame; the cost and the memory of the window fall with k squared
    (at 1080p, 86 ms a frame at full size and 8 ms at 1/3, over dog_lawn_1080p's borders)."""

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
        Property("detail", int, 400, "short side, in pixels, of the size the border is "
                 "composed at: a frame about k times larger is worked on (and its neighbours "
                 "held) at 1/k of its size, its border a little softer and k² times cheaper; "
                 "0: always at the frame's own size", minimum=0),
    )
    example = ("stages:\n  compensator: {name: warp, framing: none}\n"
               "  fill: {name: mosaic, window: 1.0}")

    def start(self, caps) -> None:
        super().start(caps)
        video = caps.video
        self.window = max(1, round(self.props["window"] / video.seconds_per_frame))
        detail = self.props["detail"]
        #: The frame's size over the size the border is worked on (a whole number).
        self.reduction = max(1, round(min(video.width, video.height) / detail)) if detail else 1

    def hold(self, picture: Picture) -> Picture:
        """The frame at the size the border is worked on (its planes' ``scales`` say so)."""
        if self.reduction == 1:
            return picture
        planes = [_shrunk(plane, self.reduction) for plane in picture.planes]
        scales = [(sx / self.reduction, sy / self.reduction) for sx, sy in picture.scales]
        return dataclasses.replace(picture, planes=planes, scales=scales, uncovered=None,
                                   shown=None)

    def fill(self, picture: Picture, around: Around) -> Picture:
        mask = picture.uncovered
        if mask is None:
            return picture
        k = self.reduction
        height, width = mask.shape
        feather = int(round(self.props["feather"] * min(width, height)))  # frame pixels
        # The grid the border is worked on: the frame at 1/k (every size below in its pixels).
        grid = _Grid(width, height, k)
        # A grid pixel is uncovered where the frame pixel at its centre is.
        small = mask if k == 1 else cv2.resize(mask.view(np.uint8), grid.size,
                                               interpolation=cv2.INTER_NEAREST_EXACT) > 0
        short = min(grid.size)
        seam = max(2, short // 50)  # the overlap band compared with the frame
        tile = max(8, short // 16)
        block = max(16, short // 24)  # boxes: the region's cover, a few pixels thicker
        tolerance = self.props["tolerance"] * float(1 << (picture.depth - 8))  # 8-bit levels
        region, distance = _near(small, max(-(-feather // k), seam), block)
        black = float(picture.black[0])
        stacks = [_Stack(picture, grid, box, region, small, distance, self.props["samples"])
                  for box in _boxes(region, block)]
        # A box stops looking after this many neighbours in a row gave it nothing: what they
        # did not show, the farther ones seldom do.
        patience = 2 * self.props["samples"]
        for neighbour in around.neighbours:
            if abs(neighbour.index - around.index) not in SPREAD:
                continue
            looking = [stack for stack in stacks if stack.idle < patience and stack.open.any()]
            if not looking:
                break
            to_neighbour = around.to_neighbour(neighbour)
            for stack in looking:
                stack.idle += 1
                covered = covered_in(to_neighbour, width, height, stack.box, 1.0 / k)
                wanted = stack.open & covered
                if not wanted.any():
                    continue
                seen = resampled(neighbour.picture, 0, to_neighbour, grid.scale(picture, 0),
                                 stack.box).astype(np.float32)
                overlap = stack.band & covered
                gain = _gain(stack.here, seen, overlap, black)
                seen = (seen - black) * gain + black
                used = wanted & stack.agreement(seen, overlap, tile, tolerance)
                if used.any():
                    stack.add(neighbour.picture, to_neighbour, used, seen, gain)
                    stack.idle = 0
        planes = [plane.copy() for plane in picture.planes]
        filled = sum(stack.compose(planes, mask, feather) for stack in stacks)
        self.post(StageData("fill", around.index, {"filled": filled / float(mask.size)}))
        return dataclasses.replace(picture, planes=planes, uncovered=None)


@dataclasses.dataclass(frozen=True)
class _Grid:
    """The frame (``width`` x ``height`` luma pixels) at 1/``k``: grid pixel j of a plane stands
    for its pixels k j ... k j + k - 1."""

    width: int
    height: int
    k: int

    @property
    def size(self) -> tuple[int, int]:
        return -(-self.width // self.k), -(-self.height // self.k)

    def scale(self, picture: Picture, index: int) -> tuple[float, float]:
        """Plane ``index``'s scale of the frame on the grid."""
        sx, sy = picture.scales[index]
        return sx / self.k, sy / self.k

    def box(self, picture: Picture, index: int, box) -> tuple[int, int, int, int]:
        """A luma box of the grid on plane ``index`` of the grid."""
        sx, sy = picture.scales[index]
        x0, y0, x1, y1 = box
        height, width = picture.planes[index].shape[:2]
        return (int(x0 * sx), int(y0 * sy), min(int(np.ceil(x1 * sx)), -(-width // self.k)),
                min(int(np.ceil(y1 * sy)), -(-height // self.k)))

    def full(self, picture: Picture, index: int, box) -> tuple[int, int, int, int]:
        """A box of plane ``index`` of the grid on that plane of the frame."""
        height, width = picture.planes[index].shape[:2]
        x0, y0, x1, y1 = (value * self.k for value in box)
        return x0, y0, min(x1, width), min(y1, height)


class _Stack:
    """For one box of the region to fill (grid pixels): up to ``samples`` values per pixel of
    every plane, nearest neighbour first, and how many each pixel has."""

    def __init__(self, picture: Picture, grid: _Grid, box, region: np.ndarray,
                 mask: np.ndarray, distance: np.ndarray, samples: int):
        self.picture, self.grid, self.box, self.samples = picture, grid, box, samples
        self.idle = 0  # neighbours in a row that gave it nothing
        x0, y0, x1, y1 = box
        self.distance = distance[y0:y1, x0:x1]  # to the uncovered pixels, in grid pixels
        inside = region[y0:y1, x0:x1]
        self.open = inside.copy()  # luma pixels of the region still taking samples
        self.band = inside & ~mask[y0:y1, x0:x1]  # the covered ones: the seam's band
        # The samples a pixel takes: the band's are checked against the frame itself (the
        # agreement) and only blended with it, so three do there.
        self.wanted = np.where(self.band, min(3, samples), samples).astype(np.uint8)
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
            pbox = box if index == 0 else grid.box(picture, index, box)
            shape = (pbox[3] - pbox[1], pbox[2] - pbox[0])
            self.boxes.append(pbox)
            self.counts.append(np.zeros(shape, np.uint8))
            # inf: no value (sorted last).
            self.values.append(np.full((samples, *shape, *plane.shape[2:]), np.inf,
                                       np.float32))
        # RGB (every plane's black the same): each plane carries brightness, so each gets the
        # gain; YUV: luma only.
        self.rgb = len(set(picture.black)) == 1
        self.here = self._current(0).astype(np.float32)  # this frame's output, on the grid

    def _current(self, index: int, box=None) -> np.ndarray:
        """This frame's plane ``index`` over ``box`` (on that plane of the grid; the stack's
        own by default), on the grid."""
        box = box or self.boxes[index]
        x0, y0, x1, y1 = self.grid.full(self.picture, index, box)
        plane = self.picture.planes[index][y0:y1, x0:x1]
        return plane if self.grid.k == 1 else _shrunk(plane, self.grid.k)

    def add(self, source: Picture, to_source: Transform, used, luma, gain) -> None:
        """``source``'s values where ``used`` (luma pixels of the box); ``luma`` is its luma
        there already, gain applied."""
        self._put(0, luma, used)
        wheres = {}  # by the plane's box size: the chroma planes share one
        for index in range(1, len(self.picture.planes)):
            pbox = self.boxes[index]
            values = resampled(source, index, to_source, self.grid.scale(self.picture, index),
                               pbox).astype(np.float32)
            if self.rgb:
                level = float(self.picture.black[index])
                values = (values - level) * gain + level
            size = (pbox[2] - pbox[0], pbox[3] - pbox[1])
            if size not in wheres:
                wheres[size] = cv2.resize(used.view(np.uint8), size,
                                          interpolation=cv2.INTER_NEAREST) > 0
            self._put(index, values, wheres[size])
        self.open &= self.counts[0] < self.wanted

    def _put(self, index, values, where) -> None:
        counts, stack = self.counts[index], self.values[index]
        pixels = np.flatnonzero(where & (counts < self.samples))
        slots = counts.reshape(-1)[pixels].astype(np.intp)
        channels = stack.shape[3:]  # an RGB plane's samples move together
        flat = stack.reshape(self.samples * counts.size, *channels)
        flat[slots * counts.size + pixels] = values.reshape(counts.size, *channels)[pixels]
        counts.reshape(-1)[pixels] += 1

    def median(self, index: int) -> np.ndarray:
        """Per pixel of the box: the median of its samples where it has three or more, else
        the nearest neighbour's; inf where none voted. (Sorted by an odd-even transposition
        network, a minimum and a maximum a pair: ten times numpy's sort of short columns.)"""
        values, count = self.values[index], self.counts[index]
        if self.samples < 3 or count.max() < 3:
            return values[0]
        rows = list(values)
        for round_ in range(self.samples):
            for i in range(round_ % 2, self.samples - 1, 2):
                rows[i], rows[i + 1] = np.minimum(rows[i], rows[i + 1]), \
                    np.maximum(rows[i], rows[i + 1])
        ordered = np.stack(rows)
        picked = count.astype(np.intp).reshape(1, *count.shape, *[1] * (values.ndim - 3))
        low = np.take_along_axis(ordered, np.maximum(picked - 1, 0) // 2, axis=0)[0]
        high = np.take_along_axis(ordered, picked // 2, axis=0)[0]
        several = (count >= 3).reshape(*count.shape, *[1] * (values.ndim - 3))
        return np.where(several, (low + high) / 2, values[0])

    def compose(self, planes, mask, feather) -> int:
        """Into ``planes`` (the output, in place): the median where the box has samples, the
        blur fill where it has none, blended across the seam (the frame weighs more the
        farther from the uncovered pixels, up to ``feather`` luma pixels), all on the grid;
        the values and the frame's weight are then scaled up to the frame, where only the
        blend itself is done. Returns the uncovered luma pixels given another frame's value."""
        filled = 0
        k = self.grid.k
        lx0, ly0, lx1, ly1 = self.grid.full(self.picture, 0, self.box)
        # The frame's distance to the uncovered pixels, in its own pixels, as a share of the
        # feather (1: a feather away or more).
        reach = np.minimum(self.distance * (k / feather), 1.0) if feather else \
            np.ones_like(self.distance)
        for index, plane in enumerate(planes):
            gx0, gy0, gx1, gy1 = gbox = self.boxes[index]
            x0, y0, x1, y1 = self.grid.full(self.picture, index, gbox)
            voted = (self.counts[index] > 0).astype(np.float32)
            values = self.median(index)
            values = np.where(values < np.inf, values, np.float32(0))
            if voted.min() < 1:  # where no neighbour gave a value, the blur fill
                margin = 8  # the blur sees the frame around the box
                around = (max(0, gx0 - margin), max(0, gy0 - margin), gx1 + margin, gy1 + margin)
                soft = blurred(self._current(index, around))
                soft = soft[gy0 - around[1]:, gx0 - around[0]:][:gy1 - gy0, :gx1 - gx0]
                # Its edge with the values the neighbours gave is blended over the feather
                # too (no hard-edged patches).
                share = voted
                if feather:
                    share = np.minimum(share, cv2.GaussianBlur(share, (0, 0), feather / 2 / k))
                if values.ndim == 3:
                    share = share[..., None]
                values = share * values + (1 - share) * soft.astype(np.float32)
            # The frame's weight: across the seam from 1/2 at the border to 1 a feather away,
            # where a neighbour gave a value; none where it shows nothing (set below, at the
            # frame's own pixels).
            size = (gx1 - gx0, gy1 - gy0)
            away = reach if index == 0 else cv2.resize(reach, size,
                                                       interpolation=cv2.INTER_NEAREST)
            weight = 1.0 - 0.5 * (1.0 - away) * voted
            if k > 1:  # up to the frame's pixels
                size = ((gx1 - gx0) * k, (gy1 - gy0) * k)
                values = cv2.resize(values, size, interpolation=cv2.INTER_LINEAR)[:y1 - y0,
                                                                                   :x1 - x0]
                weight = cv2.resize(weight, size, interpolation=cv2.INTER_LINEAR)[:y1 - y0,
                                                                                   :x1 - x0]
                voted = cv2.resize(voted, size, interpolation=cv2.INTER_LINEAR)[:y1 - y0,
                                                                                 :x1 - x0]
            if index == 0:
                uncovered = mask[y0:y1, x0:x1]
                filled = int(np.count_nonzero(uncovered & (voted > 0.5)))
            else:
                uncovered = cv2.resize(mask[ly0:ly1, lx0:lx1].view(np.uint8),
                                       (x1 - x0, y1 - y0), interpolation=cv2.INTER_AREA) > 0
            weight[uncovered] = 0.0
            if values.ndim == 3:
                weight = weight[..., None]
            # current + (values - current)(1 - weight), rounded, in place.
            mixed = plane[y0:y1, x0:x1].astype(np.float32)
            mixed -= values
            mixed *= weight
            mixed += values
            plane[y0:y1, x0:x1] = np.rint(mixed, out=mixed)
        return filled

    def agreement(self, seen: np.ndarray, overlap: np.ndarray, span: int,
                  tolerance: float) -> np.ndarray:
        """Where a neighbour whose luma here is ``seen`` may be used: its mean difference from
        the frame on their ``overlap`` along the seam, over ``span`` pixels around each band
        pixel, within ``tolerance``, as found at each pixel's nearest band pixel; where the
        seam shows nothing of it, it agrees."""
        if self.nearest is None:
            return np.ones(seen.shape, bool)
        # Only the band's own rectangle is filtered: the verdicts are read at band pixels.
        weight = overlap[self.seam].astype(np.float32)
        difference = cv2.absdiff(self.here[self.seam], seen[self.seam])
        summed = cv2.boxFilter(difference * weight, -1, (span, span), normalize=False)
        counted = cv2.boxFilter(weight, -1, (span, span), normalize=False)
        bad = np.zeros(seen.shape, bool)
        bad[self.seam] = (counted >= max(4, span // 2)) & (summed > tolerance * counted)
        return ~bad.ravel()[self.nearest]


def _near(mask: np.ndarray, reach: int, block: int) -> tuple[np.ndarray, np.ndarray]:
    """The pixels within ``reach`` of the uncovered ones (those included), and each one's
    distance to them (inf beyond): measured only in boxes around the uncovered pixels, so the
    cost follows the border, not the frame."""
    height, width = mask.shape
    region = np.zeros(mask.shape, bool)
    distance = np.full(mask.shape, np.inf, np.float32)
    for x0, y0, x1, y1 in _boxes(mask, block):
        x0, y0 = max(0, x0 - reach), max(0, y0 - reach)
        x1, y1 = min(width, x1 + reach), min(height, y1 + reach)
        near = cv2.distanceTransform((~mask[y0:y1, x0:x1]).view(np.uint8), cv2.DIST_L2, 3)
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


def _gain(here: np.ndarray, seen: np.ndarray, overlap: np.ndarray, black: float) -> float:
    """The exposure ratio of the frame (``here``) to the neighbour (``seen``) above black on
    their ``overlap`` (1 without one)."""
    where = overlap.view(np.uint8)
    if cv2.countNonZero(where) < 16:
        return 1.0
    denominator = cv2.mean(seen, mask=where)[0] - black
    if denominator <= 1.0:
        return 1.0
    return float(np.clip((cv2.mean(here, mask=where)[0] - black) / denominator, 0.7, 1.4))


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


def _shrunk(plane: np.ndarray, k: int) -> np.ndarray:
    """``plane`` at 1/``k`` of its size (rounded up), each pixel the mean of those it spans."""
    height, width = plane.shape[:2]
    return cv2.resize(plane, (-(-width // k), -(-height // k)), interpolation=cv2.INTER_AREA)


def _along(mask: np.ndarray, plane: np.ndarray) -> np.ndarray:
    """``mask`` broadcast over a plane's channels."""
    return mask[..., None] if plane.ndim == 3 else mask


@hookimpl
def stabflow_register_stages(registry):
    for fill in (BlackFill, ReplicateFill, ReflectFill, KeepFill, BlurFill, MosaicFill):
        registry.register(fill)
