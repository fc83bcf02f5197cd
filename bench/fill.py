"""How well a stabilized output's border shows the scene (issue 20, full-frame stabilization):
band PSNR against the clean rendering of a generated clip, and contact sheets of the worst
frames.

For every output frame of a generated clip (:class:`bench.clips.BenchClip` with its ``truth``):

1. the output frame is registered to the clean rendering at the same time (the scene at the
   intended camera pose, no shake, no objects) with a similarity: Shi-Tomasi corners of the
   clean frame's central :data:`CENTRE` (away from the objects' boxes), tracked into the output
   by pyramidal Lucas-Kanade, RANSAC fit (:func:`register`), then refined by Gauss-Newton on
   the pixels (:func:`_refine`): to a few hundredths of a pixel at the frame's corners, where
   a tenth would already cost the band dB;
2. the clean scene is rendered through the registration for every output pixel, straight from
   the generator's background (so output pixels beyond the clean frame's edges have a reference
   too; pixels beyond the background are left out), as limited-range luma (BT.601, what the
   encoder made of the generated frames);
3. PSNR of the outer band (:data:`BAND` of the short side, all around the frame) and of the
   centre (the central :data:`CENTRE` of each dimension: always the current frame's picture),
   both leaving out every moving object and the followed subject at this frame's own time (its
   whole box, not clipped to the input frame, mapped into the output and grown by
   :data:`GROW` of the short side). A fill that shows an object from another time in the band
   counts as an error.

Per clip: the mean band-minus-centre gap (dB; negative: the band is worse) and the share of
frames whose band is more than :data:`WORSE_DB` dB worse than their centre. The same mapping
gives each output pixel's position in the input frame, so the pixels that do not show the
current input frame (the fill mask, :func:`uncovered_mask`) come for free, and so does the
PSNR of those pixels alone (what the fill made, however thin against the band).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from bench.clips import part_at, true_boxes
from stabflow.metrics import TRACK_WIDTH, luma_frames, track

BAND = 0.08  # the band's width, share of the frame's short side
CENTRE = 0.60  # the centre: this share of each dimension, about the frame's centre
WORSE_DB = 6.0  # a frame's band is "much worse" more than this below its centre
GROW = 0.02  # object boxes grown by this share of the short side (edges, codec, warp)
MAX_DB = 100.0  # PSNR of identical pixels (instead of infinity)
MIN_UNCOVERED = 0.001  # a frame's uncovered pixels get a PSNR of their own from this share on


# -- the measure on one aligned pair ---------------------------------------------------------------

def regions(height: int, width: int, band: float = BAND,
            centre: float = CENTRE) -> tuple[np.ndarray, np.ndarray]:
    """(band, centre) bool masks of a frame: the outer ring ``band`` × the short side wide, and
    the central ``centre`` share of each dimension."""
    ring = max(1, round(band * min(height, width)))
    outer = np.ones((height, width), bool)
    outer[ring: height - ring, ring: width - ring] = False
    middle = np.zeros((height, width), bool)
    dy, dx = round(height * (1 - centre) / 2), round(width * (1 - centre) / 2)
    middle[dy: height - dy, dx: width - dx] = True
    return outer, middle


def psnr(a: np.ndarray, b: np.ndarray, mask: np.ndarray) -> float | None:
    """PSNR (dB, 8-bit peak) of ``a`` against ``b`` over ``mask``; None on an empty mask,
    :data:`MAX_DB` where they are equal."""
    if not mask.any():
        return None
    error = a[mask].astype(np.float64) - b[mask].astype(np.float64)
    mse = float(np.mean(error ** 2))
    return MAX_DB if mse <= 255.0 ** 2 / 10 ** (MAX_DB / 10) else \
        float(10 * np.log10(255.0 ** 2 / mse))


def band_psnr(shown: np.ndarray, reference: np.ndarray, valid: np.ndarray | None = None,
              band: float = BAND, centre: float = CENTRE) -> tuple[float | None, float | None]:
    """(band PSNR, centre PSNR) in dB of ``shown`` against ``reference`` (same shape, already
    aligned), over the pixels ``valid`` leaves in (all by default; False: objects, no
    reference)."""
    outer, middle = regions(*shown.shape[:2], band, centre)
    if valid is not None:
        outer, middle = outer & valid, middle & valid
    return psnr(shown, reference, outer), psnr(shown, reference, middle)


# -- the clean scene and the geometry ------------------------------------------------------------

def _pixels(vector, clip) -> np.ndarray:
    """A pose vector of ``clip`` as a 3x3 matrix on top-left-origin pixels."""
    return clip.kind.from_vector(vector).to_pixels(clip.width, clip.height)


def input_to_clean(part, local: int) -> np.ndarray:
    """3x3: a pixel of input frame ``local`` of ``part`` (a SyntheticClip) to where the same
    scene point is in the clean rendering of that frame (intended pose ∘ true pose⁻¹)."""
    return _pixels(part.intended[local], part) @ np.linalg.inv(_pixels(part.poses[local], part))


_LUMA: dict[int, np.ndarray] = {}


def _background_luma(part) -> np.ndarray:
    """The generator's background as limited-range BT.601 luma, float32 (kept per part)."""
    key = id(part.background)
    if key not in _LUMA:
        if len(_LUMA) > 8:
            _LUMA.clear()
        background = part.background
        grey = (cv2.cvtColor(background, cv2.COLOR_BGR2GRAY) if background.ndim == 3
                else background).astype(np.float32)
        _LUMA[key] = 16.0 + grey * (219.0 / 255.0)
    return _LUMA[key]


def clean_view(part, local: int, to_clean: np.ndarray,
               shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """The clean scene of frame ``local`` seen through ``to_clean`` (3x3, output pixel to clean
    pixel): limited-range luma (float32, ``shape``) for every output pixel, from the generator's
    background as :meth:`SyntheticClip.frame` samples it, and a mask of the pixels the
    background reaches (beyond it: no reference)."""
    bh, bw = part.background.shape[:2]
    to_background = np.array([[1.0, 0, (bw - part.width) / 2.0],
                              [0, 1.0, (bh - part.height) / 2.0], [0, 0, 1.0]])
    matrix = to_background @ np.linalg.inv(_pixels(part.intended[local], part)) @ to_clean
    size = (shape[1], shape[0])
    flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
    luma = cv2.warpAffine(_background_luma(part), matrix[:2], size, flags=flags,
                          borderMode=cv2.BORDER_REPLICATE)
    reached = cv2.warpAffine(np.ones((bh - 2, bw - 2), np.uint8),
                             (np.array([[1.0, 0, -1], [0, 1, -1], [0, 0, 1]]) @ matrix)[:2], size,
                             flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP,
                             borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    return luma, reached > 0


def boxes_mask(boxes, matrix: np.ndarray, shape: tuple[int, int], grow: float) -> np.ndarray:
    """bool (``shape``): the boxes (x0, y0, x1, y1: columns x0 to x1 - 1, rows y0 to y1 - 1),
    grown by ``grow`` px, mapped by ``matrix`` (3x3) and filled."""
    mask = np.zeros(shape, np.uint8)
    for x0, y0, x1, y1 in boxes:
        x0, y0, x1, y1 = x0 - grow, y0 - grow, x1 - 1 + grow, y1 - 1 + grow  # pixel centres
        corners = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], np.float64)
        mapped = cv2.perspectiveTransform(corners[None], matrix)[0]
        if np.all(np.abs(mapped) < 1e6):
            cv2.fillConvexPoly(mask, np.round(mapped * 16).astype(np.int32), 1, cv2.LINE_8,
                               shift=4)
    return mask > 0


def uncovered_mask(to_input: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """bool (``shape``): output pixels whose position in the input frame (``to_input``, 3x3,
    output pixel to input pixel) lies outside it: what does not show the current input frame."""
    size = (shape[1], shape[0])
    inside = cv2.warpAffine(np.ones(shape, np.uint8), to_input[:2], size,
                            flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP,
                            borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    return inside == 0


#: Lucas-Kanade (window, pyramid levels) tried in turn: a weak, soft scene loses its corners at
#: a fourth level (gen_follow_pan_weak: 10 of 290 kept), and two levels still reach a 10 % zoom.
TRACKING = ((21, 3), (31, 2))


def _fit(a: np.ndarray, b: np.ndarray, mask: np.ndarray) -> np.ndarray | None:
    """3x3 similarity taking pixels of ``b`` to pixels of ``a`` (corners of ``a`` in ``mask``
    tracked into ``b``), frames wider than TRACK_WIDTH tracked downscaled; None if unreliable."""
    scale = 1.0
    if a.shape[1] > TRACK_WIDTH:
        scale = a.shape[1] / TRACK_WIDTH
        size = (TRACK_WIDTH, round(a.shape[0] / scale))
        a, b = (cv2.resize(im, size, interpolation=cv2.INTER_AREA) for im in (a, b))
        mask = cv2.resize(mask, size, interpolation=cv2.INTER_NEAREST)
    for window, levels in TRACKING:
        tracked = track(a, b, mask, 400, max(6, round(a.shape[1] / 80)), window, levels)
        if tracked is not None:
            break
    else:
        return None
    corners, found = tracked
    matrix, inliers = cv2.estimateAffinePartial2D(found, corners, method=cv2.RANSAC,
                                                  ransacReprojThreshold=1.0, maxIters=4000,
                                                  confidence=0.999, refineIters=20)
    if matrix is None or np.count_nonzero(inliers) < 12:
        return None
    to_full = np.diag([scale, scale, 1.0])
    return to_full @ np.vstack([matrix, [0.0, 0.0, 1.0]]) @ np.linalg.inv(to_full)


def register(shown: np.ndarray, part, local: int, exclude=()) -> np.ndarray | None:
    """3x3 similarity taking output pixels to clean pixels of frame ``local`` of ``part``:
    corners of the clean frame's central :data:`CENTRE` outside ``exclude`` (boxes in clean
    pixels) tracked into ``shown`` (uint8 luma) and fitted (RANSAC), then refined on the
    pixels themselves (:func:`_refine`). None where the fit fails."""
    h, w = shown.shape
    centre = np.zeros((h, w), np.uint8)
    dy, dx = round(h * (1 - CENTRE) / 2), round(w * (1 - CENTRE) / 2)
    centre[dy: h - dy, dx: w - dx] = 255
    clean, _ = clean_view(part, local, np.eye(3), (h, w))
    mask = centre.copy()
    mask[boxes_mask(exclude, np.eye(3), (h, w), GROW * min(h, w))] = 0
    first = _fit(_u8(clean), shown, mask)
    if first is None:
        return None
    return _refine(shown, part, local, first, exclude, centre > 0)


#: Gauss-Newton steps of :func:`_refine`, and the most pixels each uses.
REFINE_STEPS, REFINE_PIXELS = 3, 200_000


def _refine(shown: np.ndarray, part, local: int, to_clean: np.ndarray, exclude,
            centre: np.ndarray) -> np.ndarray:
    """``to_clean`` refined by Gauss-Newton steps on the similarity's four parameters (scale
    and rotation about the frame's centre, shift), minimising the squared luma difference
    between ``shown`` and the clean scene seen through it over ``centre`` minus the boxes
    ``exclude`` (clean pixels): a corner fit leaves a tenth of a pixel at the frame's edges,
    which the band's PSNR would take for a fill error. Both sides are blurred (σ 1 px) for the
    gradients; a step that does not lower the error is not taken."""
    h, w = shown.shape
    xs, ys = _grid(h, w)
    target = cv2.GaussianBlur(shown.astype(np.float32), (0, 0), 1.0)
    to_centre = np.array([[1.0, 0, -(w - 1) / 2.0], [0, 1, -(h - 1) / 2.0], [0, 0, 1]])
    boxes = boxes_mask(exclude, np.eye(3), (h, w), GROW * min(h, w))  # in clean pixels
    best = None
    for _ in range(REFINE_STEPS + 1):
        reference, reached = clean_view(part, local, to_clean, (h, w))
        reference = cv2.GaussianBlur(reference, (0, 0), 1.0)
        mask = centre & reached & ~_pulled(boxes, to_clean, (h, w))
        mask &= cv2.erode(reached.astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
        stride = max(1, int(np.ceil(np.sqrt(mask.sum() / REFINE_PIXELS))))
        sparse = np.zeros_like(mask)
        sparse[::stride, ::stride] = True
        mask &= sparse
        if mask.sum() < 100:
            break
        residual = (target - reference)[mask].astype(np.float64)
        error = float(np.mean(residual ** 2))
        if best is not None and error >= best[0]:
            return best[1]  # the last step did not help
        best = (error, to_clean)
        gx = cv2.Sobel(reference, cv2.CV_32F, 1, 0, ksize=3)[mask] / 8.0
        gy = cv2.Sobel(reference, cv2.CV_32F, 0, 1, ksize=3)[mask] / 8.0
        x, y = xs[mask], ys[mask]
        jacobian = np.column_stack([gx * x + gy * y, gy * x - gx * y, gx, gy]).astype(np.float64)
        try:
            a, b, tx, ty = np.linalg.solve(jacobian.T @ jacobian, jacobian.T @ residual)
        except np.linalg.LinAlgError:
            break
        step = np.array([[1 + a, -b, tx], [b, 1 + a, ty], [0, 0, 1]])
        to_clean = to_clean @ np.linalg.inv(to_centre) @ step @ to_centre
    return best[1] if best is not None else to_clean


_GRIDS: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}


def _grid(h: int, w: int) -> tuple[np.ndarray, np.ndarray]:
    """(x, y) of every pixel about the frame's centre, float32 (kept per size)."""
    if (h, w) not in _GRIDS:
        ys, xs = np.mgrid[0:h, 0:w].astype(np.float32)
        _GRIDS.clear()
        _GRIDS[(h, w)] = (xs - (w - 1) / 2.0, ys - (h - 1) / 2.0)
    return _GRIDS[(h, w)]


def _pulled(boxes_in_clean: np.ndarray, to_clean: np.ndarray, shape) -> np.ndarray:
    """A mask in clean pixels seen in the output's pixels through ``to_clean``."""
    return cv2.warpAffine(boxes_in_clean.astype(np.uint8), to_clean[:2], (shape[1], shape[0]),
                          flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP,
                          borderMode=cv2.BORDER_CONSTANT, borderValue=0) > 0


def _u8(image: np.ndarray) -> np.ndarray:
    return np.clip(image + 0.5, 0, 255).astype(np.uint8)


# -- per frame, per clip ---------------------------------------------------------------------------

@dataclass
class FrameFill:
    """One output frame's figures; ``to_clean`` is None where the registration failed."""

    index: int
    band_db: float | None = None
    centre_db: float | None = None
    uncovered: float | None = None  # share of output pixels not showing the current input frame
    to_clean: np.ndarray | None = field(default=None, repr=False)  # 3x3 output px -> clean px
    uncovered_db: float | None = None  # PSNR of those pixels alone (None: too few of them)

    @property
    def gap_db(self) -> float | None:
        if self.band_db is None or self.centre_db is None:
            return None
        return self.band_db - self.centre_db


@dataclass
class FillMeasure:
    """A video's fill figures over its frames."""

    frames: list[FrameFill] = field(repr=False)

    @property
    def measured(self) -> list[FrameFill]:
        return [frame for frame in self.frames if frame.gap_db is not None]

    @property
    def lost(self) -> int:
        return len(self.frames) - len(self.measured)

    def _mean(self, figure: str) -> float | None:
        """The mean of a frame ``figure`` over the measured frames that have it."""
        values = [getattr(frame, figure) for frame in self.measured]
        values = [value for value in values if value is not None]
        return float(np.mean(values)) if values else None

    @property
    def gap_db(self) -> float | None:
        """Mean band-minus-centre PSNR over the measured frames, dB (negative: band worse)."""
        return self._mean("gap_db")

    @property
    def worse_share(self) -> float | None:
        """Share of measured frames whose band is more than WORSE_DB below their centre."""
        gaps = [frame.gap_db for frame in self.measured]
        return float(np.mean([gap < -WORSE_DB for gap in gaps])) if gaps else None

    @property
    def band_db(self) -> float | None:
        return self._mean("band_db")

    @property
    def centre_db(self) -> float | None:
        return self._mean("centre_db")

    @property
    def uncovered(self) -> float | None:
        return self._mean("uncovered")

    @property
    def uncovered_db(self) -> float | None:
        """Mean PSNR of the pixels not showing the current input frame (what a fill made),
        over the frames with at least MIN_UNCOVERED of them."""
        return self._mean("uncovered_db")

    def worst(self, count: int) -> list[FrameFill]:
        """The ``count`` measured frames with the lowest band PSNR, worst first."""
        return sorted(self.measured, key=lambda frame: frame.band_db)[:count]


def frame_fill(shown: np.ndarray, truth, index: int) -> FrameFill:
    """The figures of output frame ``index`` (``shown``: its uint8 luma) of a generated clip
    whose generator clip is ``truth`` (a SyntheticClip or a spliced one)."""
    part, local = part_at(truth, index)
    h, w = shown.shape
    to_clean_from_input = input_to_clean(part, local)
    boxes = true_boxes(truth, index)
    grow = GROW * min(h, w)
    in_clean = [_mapped_box(box, to_clean_from_input) for box in boxes]
    to_clean = register(shown, part, local, in_clean)
    if to_clean is None:
        return FrameFill(index)
    reference, valid = clean_view(part, local, to_clean, (h, w))
    valid &= ~boxes_mask(boxes, np.linalg.inv(to_clean) @ to_clean_from_input, (h, w), grow)
    band_db, centre_db = band_psnr(shown, reference, valid)
    to_input = np.linalg.inv(to_clean_from_input) @ to_clean
    uncovered = uncovered_mask(to_input, (h, w))
    made = uncovered & valid
    uncovered_db = psnr(shown, reference, made) if made.mean() >= MIN_UNCOVERED else None
    return FrameFill(index, band_db, centre_db, float(uncovered.mean()), to_clean, uncovered_db)


def _mapped_box(box, matrix) -> tuple[float, float, float, float]:
    """The bounding box of ``box`` mapped by ``matrix``."""
    x0, y0, x1, y1 = box
    corners = np.array([[[x0, y0], [x1, y0], [x1, y1], [x0, y1]]], np.float64)
    mapped = cv2.perspectiveTransform(corners, matrix)[0]
    return (*mapped.min(axis=0), *mapped.max(axis=0))


def measure_fill(video: Path, truth, every: int = 1) -> FillMeasure:
    """:func:`frame_fill` on every frame (or every ``every``-th) of ``video`` (a stabilized
    output of the generated clip ``truth``, or the clip itself: its floor, about 0 dB)."""
    frames = []
    for index, shown in enumerate(luma_frames(video)):
        if index >= len(truth):
            break
        if index % every == 0:
            frames.append(frame_fill(shown, truth, index))
    return FillMeasure(frames)


# -- contact sheets --------------------------------------------------------------------------------

def _bgr_frames(path: Path, wanted: set[int]) -> dict[int, np.ndarray]:
    import av

    found = {}
    with av.open(str(path)) as container:
        for index, frame in enumerate(container.decode(container.streams.video[0])):
            if index in wanted:
                found[index] = frame.to_ndarray(format="bgr24")
            if len(found) == len(wanted):
                break
    return found


def _label(panel: np.ndarray, text: str) -> np.ndarray:
    strip = np.zeros((18, panel.shape[1], 3), np.uint8)
    cv2.putText(strip, text, (4, 13), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (255, 255, 255), 1,
                cv2.LINE_AA)
    return np.vstack([strip, panel])


def contact_sheet(source: Path, output: Path, truth, measure: FillMeasure, target: Path,
                  title: str, count: int = 4, width: int = 320) -> Path | None:
    """A PNG of the ``count`` frames of ``output`` with the lowest band PSNR: for each, side by
    side, the input frame, the output frame, the fill mask (white: output pixels not showing
    the current input frame, from the registration; the band's inner edge drawn in grey, the
    left-out object boxes in dark grey) and the output's error against the clean scene
    (|output − clean| × 4 on luma, objects left out in blue), each panel ``width`` px wide, with
    a label. None if no frame was measured."""
    worst = measure.worst(count)
    if not worst:
        return None
    wanted = {frame.index for frame in worst}
    inputs, outputs = _bgr_frames(source, wanted), _bgr_frames(output, wanted)
    rows = []
    for frame in worst:
        if frame.index not in inputs or frame.index not in outputs:
            continue
        picture, shown = inputs[frame.index], outputs[frame.index]
        h, w = shown.shape[:2]
        part, local = part_at(truth, frame.index)
        to_input = np.linalg.inv(input_to_clean(part, local)) @ frame.to_clean
        boxes = boxes_mask(true_boxes(truth, frame.index),
                           np.linalg.inv(to_input), (h, w), GROW * min(h, w))
        mask = np.where(uncovered_mask(to_input, (h, w)), 255, 0).astype(np.uint8)
        mask = cv2.cvtColor(mask, cv2.COLOR_GRAY2BGR)
        mask[boxes & (mask[:, :, 0] == 0)] = (70, 70, 70)
        ring = max(1, round(BAND * min(h, w)))
        cv2.rectangle(mask, (ring, ring), (w - 1 - ring, h - 1 - ring), (128, 128, 128), 1)
        reference, valid = clean_view(part, local, frame.to_clean, (h, w))
        luma = cv2.cvtColor(shown, cv2.COLOR_BGR2GRAY).astype(np.float32) * (219 / 255) + 16
        error = cv2.cvtColor(_u8(4 * np.abs(luma - reference)), cv2.COLOR_GRAY2BGR)
        error[boxes | ~valid] = (160, 60, 0)
        scale = width / w
        size = (width, round(h * scale))
        panels = [cv2.resize(image, size, interpolation=cv2.INTER_AREA)
                  for image in (picture, shown, mask, error)]
        names = [f"input #{frame.index}",
                 f"output: band {frame.band_db:.1f} dB, centre {frame.centre_db:.1f} dB",
                 f"fill mask: {100 * frame.uncovered:.1f} % not this frame",
                 f"|out - clean| x4: gap {frame.gap_db:+.1f} dB"]
        rows.append(np.hstack([_label(panel, name) for panel, name in zip(panels, names)]))
    if not rows:
        return None
    head = np.zeros((22, rows[0].shape[1], 3), np.uint8)
    cv2.putText(head, title, (4, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1,
                cv2.LINE_AA)
    target.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(target), np.vstack([head, *rows]))
    return target
