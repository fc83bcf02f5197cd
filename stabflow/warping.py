"""Compensators that warp every plane (equation 9 at full resolution: ``cv2.warpAffine``, or
``cv2.warpPerspective`` for a projective camera path), with framing that hides the borders; what
stays uncovered is said on the picture for the pipeline's fill (:class:`stabflow.Fill`). ``warp``
is this class as it is; ``show`` draws on it; a third-party compensator subclasses
:class:`WarpingCompensator` to get the framing.
"""

from __future__ import annotations

import dataclasses
import itertools
from collections import deque

import cv2
import numpy as np

from .bus import Note, StageData, Warning as BusWarning
from .errors import NoEffect, StageError
from .filling import uncovered_mask
from .geometry import Transform, area_inside, needed_zoom
from .properties import Property
from .media import Picture
from .stage import Compensator

INTERPOLATIONS = {"nearest": cv2.INTER_NEAREST, "linear": cv2.INTER_LINEAR,
                  "cubic": cv2.INTER_CUBIC, "lanczos": cv2.INTER_LANCZOS4}
FRAMINGS = ("none", "zoom", "window", "auto", "adaptive")
PLAN_BATCH = 1024  # warps surveyed at once when planning auto (vectorised, bounded memory)
#: The zoom budget of auto and adaptive framing without a crop-aware smoother or max_crop.
MAX_CROP = 0.15


class WarpingCompensator(Compensator):
    """Resamples each plane in its own format (no colour conversion): the output at p shows the
    input at ``warp(p / zoom)``, so a zoom above 1 magnifies about the centre and hides borders.

    Framing chooses the zoom: ``none`` (1), ``zoom`` (fixed), ``window`` (fixed, the one that
    hides a crop-aware smoother's crop window: no border, in one pass), ``auto`` (the smallest
    static zoom
    that shows no border on any frame) and ``adaptive`` (per frame, the smallest zoom that shows
    no border, changed by at most ``zoom_rate`` per second so it is not seen breathing), both
    within a budget: ``max_crop``, and a crop-aware smoother's crop window (its corrections
    never leave it, so with ``max_crop`` unset no frame shows a border; a smaller ``max_crop``
    leaves what the window's corrections uncover beyond it to the fill), else
    :data:`MAX_CROP`. ``auto`` needs every warp first (two passes; on a
    live stream, which never ends, it is the budget's zoom). ``adaptive`` looks ahead only as
    far as its zoom takes to rise to the budget's (64 frames at 10 % and 5 %/s, 30 fps): each
    frame's zoom is then the one a plan over the whole clip gives, in one pass. Where the
    budget is not enough, the picture's ``uncovered`` pixels (the edge stretched, so that
    interpolation at it sees no black) are left to the pipeline's fill. Each frame's crop and
    border share go on the bus.
    """

    properties = (
        Property("interpolation", str, "linear", "resampling filter",
                 choices=tuple(INTERPOLATIONS)),
        Property("framing", str, "none", "none: no zoom; zoom: the fixed `zoom`; window: the "
                 "fixed zoom that hides the crop-aware smoother's crop window (one pass); auto: "
                 "the smallest static zoom with no border (two passes); adaptive: per-frame "
                 "zoom, rate-limited, looking ahead as far as it takes to rise to the budget's "
                 "(both within the budget)", choices=FRAMINGS),
        Property("zoom", float, 1.0, "framing: zoom only: fixed zoom about the centre",
                 minimum=1.0),
        Property("max_crop", float, None, "auto and adaptive: the largest share of each "
                 "dimension the zoom may cut, within a crop-aware smoother's crop window (what "
                 "its corrections uncover beyond max_crop goes to the fill); null: the crop "
                 f"window, or {MAX_CROP:g} without one", minimum=0.0, maximum=0.5,
                 exclusive_minimum=True, nullable=True),
        Property("zoom_rate", float, 0.05, "adaptive: the largest zoom change per second "
                 "(a share of the zoom)", minimum=0.0, exclusive_minimum=True),
        Property("correction", str, "composed", "how a frame's warp comes from its pose and "
                 "desired pose: composed (pose ∘ desired⁻¹, exact for any camera path) or "
                 "printed (eq. 9 as printed: rotate by θ_k and shift by d_k, the differences of "
                 "the accumulated and the desired angle and translation; equal to first order, "
                 "off by (1 - R(θ_k)) d on a path far from frame 0; translation and rigid paths "
                 "only)", choices=("composed", "printed")),
    )

    moved = {"border": "stages.fill: black, replicate, reflect, keep, blur or mosaic"}

    @classmethod
    def check(cls, props: dict, given: frozenset) -> None:
        path = f"stages.{cls.kind}"
        needs = {"zoom": ("zoom",), "max_crop": ("auto", "adaptive"), "zoom_rate": ("adaptive",)}
        for key, framings in needs.items():
            if key in given and props["framing"] not in framings:
                raise NoEffect(f"{path}.{key}", f"only applies to framing: "
                               f"{' or '.join(framings)} (framing is {props['framing']})",
                               ("framing",))

    def __init__(self, **props):
        super().__init__(**props)
        self._batch: list[np.ndarray] = []  # auto: warps not yet surveyed
        self._most, self._over, self._planned = 1.0, 0, 0
        self._zoom = self.props["zoom"] if self.props["framing"] == "zoom" else 1.0
        self._index = 0

    def start(self, caps) -> None:
        """``printed`` correction needs a path of angle and translation. ``window`` zooms by
        the crop-aware smoother's window. ``auto`` asks for the whole clip's warps,
        ``adaptive`` for the ``lookahead`` next ones, within a budget bounded by
        ``max_crop`` and by a crop-aware smoother's crop window (its corrections never leave
        it)."""
        super().start(caps)
        if self.props["correction"] == "printed" and \
                not set(caps.transform.components) <= {"x", "y", "theta"}:
            raise StageError(f"{self}: correction: printed is eq. (9), for a path of x, y and "
                             f"θ; the motion model's is {caps.transform.kind} "
                             f"({', '.join(caps.transform.components)})")
        if self.props["framing"] == "window":
            if caps.crop is None:
                raise StageError(f"{self}: framing: window needs a crop-aware smoother "
                                 "(set the smoother's max_crop)")
            self._zoom = 1.0 / (1.0 - caps.crop)
        if self.props["framing"] in ("auto", "adaptive"):
            budgets = [b for b in (caps.crop, self.props["max_crop"]) if b is not None]
            self._budget = min(budgets) if budgets else MAX_CROP
            if self.props["framing"] == "auto":
                # One zoom for a whole clip; for one that is never whole (a live stream), the
                # one its budget hides.
                self.lookahead = None
                if caps.live:
                    self.lookahead, self._zoom = 0, 1.0 / (1.0 - self._budget)
            else:
                # A zoom rising at most zoom_rate per second reaches the budget's in this many
                # frames: looking that far ahead, the streamed zoom is the planned one exactly.
                self._step = -np.log1p(-min(self.props["zoom_rate"] *
                                            caps.video.seconds_per_frame, 0.999))
                self._top = -np.log1p(-self._budget)  # log of the budget's zoom
                self.lookahead = int(np.ceil(self._top / self._step))
                self._ahead: deque[float] = deque()  # log needed zooms, from the next frame
                self._last = 0.0  # the previous frame's log zoom

    def correction(self, pose: Transform, desired: Transform) -> Transform:
        """``composed``: ``pose ∘ desired⁻¹``. ``printed``, eq. (9): with θ_k and d_k the
        differences of the accumulated and the desired rotation and translation, the output at
        x̂ shows the input at ``R(θ_k) x̂ + d_k`` (eq. 9 solved for the input point)."""
        if self.props["correction"] == "composed":
            return pose @ desired.inverse
        return type(pose).from_vector(pose.vector - desired.vector)

    def plan(self, warp: Transform) -> None:
        """adaptive: keep each frame's needed zoom until the frame is compensated (a float a
        frame; a two-pass run holds the whole clip's, a one-pass run the lookahead's). auto:
        gather the warps in small batches and keep only the largest need: memory stays flat
        however long the clip."""
        if self.props["framing"] == "adaptive":
            video = self.caps.video
            need = float(needed_zoom(warp.params[None], video.width, video.height)[0])
            self._ahead.append(min(float(np.log(max(need, 1.0))), self._top))
            self._planned += 1
            self._most = max(self._most, need)
            self._over += need > (1 + 1e-9) / (1.0 - self._budget)
            return
        self._batch.append(warp.params)
        if len(self._batch) >= PLAN_BATCH:
            self._survey()

    def planned(self) -> None:
        """auto: the zoom, the largest need within the budget (float32). adaptive zooms are
        worked out frame by frame; only the warning is left."""
        if self.props["framing"] == "auto":
            self._survey()
            self._zoom = float(np.minimum(np.float32(self._most),
                                          np.float32(1.0 / (1.0 - self._budget))))
        self._say_over()

    def _say_over(self) -> None:
        if not self._over:
            return
        # max_crop under a crop window: what the corrections uncover beyond it is the fill's
        # by choice (fast's design), said as a note, not a warning.
        window = self.caps.crop
        chosen = window is not None and self._budget < window
        text = (f"{self._over} of {self._planned} frames need more than max_crop "
                f"{self._budget:g} (up to {1 - 1 / self._most:.3f}"
                f"{f', within the crop window {window:g}' if chosen else ''}); "
                "their borders are left to the fill")
        self.post(Note("compensator", text) if chosen else BusWarning("compensator", text))

    def _streamed_zoom(self) -> float:
        """The next frame's adaptive zoom: the smallest at or above its need whose change from
        the previous frame's is within zoom_rate, and which rises in time for the needs ahead
        (the envelope of ``z[t] = max(need[t], z[t ± 1] (1 - rate))`` over the ``lookahead``
        frames planned after it: a need further ahead is met by rising later), rounded up one
        step (float32). In a two-pass run every frame's need is known before the first is
        compensated; only the ``lookahead`` next ones are read."""
        ahead = self._ahead
        window = itertools.islice(ahead, self.lookahead + 1)
        log = max([self._last - self._step] +
                  [need - distance * self._step for distance, need in enumerate(window)])
        if ahead:
            ahead.popleft()
        self._last = max(log, 0.0)
        return float(np.nextafter(np.float32(np.exp(self._last)), np.float32(np.inf)))

    def _survey(self) -> None:
        """The largest needed zoom of the batch gathered so far (auto)."""
        if not self._batch:
            return
        video = self.caps.video
        needed = needed_zoom(np.stack(self._batch), video.width, video.height)
        self._batch.clear()
        self._planned += len(needed)
        self._most = max(self._most, float(needed.max()))
        self._over += int(np.count_nonzero(needed > (1 + 1e-9) / (1.0 - self._budget)))

    def compensate(self, picture: Picture, warp: Transform) -> Picture:
        zoom = self._streamed_zoom() if self.props["framing"] == "adaptive" else self._zoom
        if zoom != 1.0:
            warp = Transform(warp.params @ np.diag([1.0 / zoom, 1.0 / zoom, 1.0]))
        flags = INTERPOLATIONS[self.props["interpolation"]] | cv2.WARP_INVERSE_MAP
        affine = warp.is_affine
        bare = border_share(warp, picture.width, picture.height)
        planes = []
        for plane, (sx, sy) in zip(picture.planes, picture.scales):
            matrix = warp.to_pixels(picture.width, picture.height, sx, sy)
            resample = cv2.warpAffine if affine else cv2.warpPerspective
            planes.append(resample(plane, matrix[:2] if affine else matrix,
                                   (plane.shape[1], plane.shape[0]), flags=flags,
                                   borderMode=cv2.BORDER_REPLICATE))
        uncovered = uncovered_mask(warp, picture.width, picture.height) if bare else None
        # The share the fill is given, counted in the pixels it is given them in.
        bare = float(uncovered.mean()) if uncovered is not None else 0.0
        self.post(StageData("compensator", self._index, {
            "zoom": float(zoom), "crop": float(1.0 - 1.0 / zoom), "border": bare}))
        self._index += 1
        return dataclasses.replace(picture, planes=planes, uncovered=uncovered, shown=warp)


def border_share(warp: Transform, width: int, height: int) -> float:
    """The share of the output frame that shows no input: the frame minus the input's outline
    (its corners mapped to the output), intersected with the frame."""
    frame = np.array([[0, 0], [width, 0], [width, height], [0, height]], np.float64)
    to_input = warp.to_pixels(width, height)
    outline = cv2.perspectiveTransform(frame[None], np.linalg.inv(to_input))[0]
    share = 1.0 - area_inside(outline, width, height) / (width * height)
    return float(share) if share > 1e-6 else 0.0  # below: rounding of corners on the edge
