"""What every built-in smoother shares: :class:`PathSmoother` and the crop window it keeps.

A :class:`PathSmoother` subclass only smooths (``prepare``, ``smooth``, ``smooth_finish``); the
base turns each smoothed pose into the released one, the same way for every smoother::

    smoothed  -> horizon_lock (θ := the reference frame's) -> blend with the measured pose
              -> max_shift / max_angle (clip desired − measured) -> max_crop (CropWindow.fit)

With ``auto_crop`` the crop window changes over time (:class:`CropBudget`).
``tripod`` replaces the smoothing by the reference frame's pose. Strength is in seconds and
turned into frames with the stream's rate (:meth:`PathSmoother.frames`), so the same motion in
seconds is smoothed the same at any frame rate. θ is unwrapped against the previous pose before
smoothing (a roll through ±π does not jump) and wrapped again on release.

Third-party smoothers subclass :class:`PathSmoother` and get every shared property, its checks
and the crop guarantee: a subclass's ``properties`` lists only its own, and one with a shared
name (its own default or documentation) replaces the shared one.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from .errors import ConfigError, NoEffect
from .geometry import RigidTransform, Transform, needed_zoom, wrap_angle
from .properties import Property
from .stage import Smoother

# A Gaussian kernel exp(-(k / (N/2))²) over ±N frames (vid.stab's) halves the amplitude of
# motion at CUTOFF / N radians per frame; the kalman smoother maps its strength to the same.
CUTOFF = 4.0 * math.sqrt(math.log(2.0))

# What the base turns a smoothed pose into; with tripod on, only these still have an effect.
SHARED_STEPS = ("blend", "max_shift", "max_angle", "max_crop", "auto_crop", "tripod",
                "horizon_lock", "reference")


@dataclass
class CropWindow:
    """The centred window of ``(1 - crop)`` times a ``width`` x ``height`` frame, and the test a
    correction must pass: the warp ``pose @ inverse(desired)`` (the compensator samples the
    input at ``warp(p)``) maps the window's corners inside the frame, so a compensator that
    zooms by ``1 / (1 - crop)`` shows no border. Corners suffice: every transform kind maps the
    window's edges to straight lines, and the frame is convex. Extents are those of the pixel
    centres, ``±(W - 1) / 2`` (centre-origin, as in :mod:`stabflow.geometry`): the outermost
    samples an output shows and the input holds, as the compensator measures borders."""

    width: int
    height: int
    crop: float
    corners: np.ndarray = field(init=False)  # (4, 2), centre-origin
    half: np.ndarray = field(init=False)  # ((W - 1) / 2, (H - 1) / 2): the frame's edges

    def __post_init__(self):
        self.half = (np.array([self.width, self.height], dtype=np.float64) - 1.0) / 2.0
        x, y = (1.0 - self.crop) * self.half
        self.corners = np.array([[-x, -y], [x, -y], [x, y], [-x, y]])

    def warped(self, kind: type[Transform], measured: np.ndarray,
               desired: np.ndarray) -> np.ndarray:
        """``(4, 2)``: where the warp from ``measured`` to ``desired`` (path vectors) takes the
        corners, i.e. the input the output's corners show."""
        return Transform(_warp(kind, measured, desired))(self.corners)

    def holds(self, kind: type[Transform], measured: np.ndarray, desired: np.ndarray) -> bool:
        """Whether the warp from ``measured`` to ``desired`` keeps the corners in the frame
        (and, for a homography, in front of the camera)."""
        warp = _warp(kind, measured, desired)
        ahead = self.corners @ warp[2, :2] + warp[2, 2] > 0
        return bool(np.all(ahead) and np.all(np.abs(Transform(warp)(self.corners)) <= self.half))

    def fit(self, kind: type[Transform], measured: np.ndarray, desired: np.ndarray,
            steps: int = 30) -> np.ndarray:
        """``desired``, or where it would show a border, ``measured + t (desired − measured)``
        for the largest ``t`` in [0, 1] bisection finds inside (t = 0, no correction, always
        is): generic for every transform kind, and never further from ``desired`` than needed."""
        if self.holds(kind, measured, desired):
            return desired
        low, high = 0.0, 1.0
        for _ in range(steps):
            middle = (low + high) / 2.0
            if self.holds(kind, measured, measured + middle * (desired - measured)):
                low = middle
            else:
                high = middle
        return measured + low * (desired - measured)

    def jacobian(self, kind: type[Transform], measured: np.ndarray,
                 step: float = 1e-5) -> np.ndarray:
        """``(8, C)``: how the warped corners (x, y of each, in order) move per unit of each
        component of ``desired`` about ``desired = measured``, where the warp is the identity:
        the linearised constraint ``|corners + J (desired − measured)| <= half``. By central
        differences, so it holds for every transform kind; entries within their rounding
        error (``step`` px per unit) are exact zeros, which keeps a linear programme on them
        well conditioned."""
        columns = []
        for component in range(len(measured)):
            delta = np.zeros(len(measured))
            delta[component] = step
            moved = [self.warped(kind, measured, measured + sign * delta) for sign in (1, -1)]
            columns.append(((moved[0] - moved[1]) / (2.0 * step)).reshape(-1))
        jacobian = np.column_stack(columns)
        jacobian[np.abs(jacobian) < step] = 0.0
        return jacobian


class CropBudget:
    """The crop window of ``auto_crop``, frame by frame: ``FACTOR`` times the crop that 9 frames
    in 10 within ±``SPAN`` seconds need under a light smoothing (a Gaussian of ``sigma``
    seconds on the measured path; vid.stab's ``smoothing=N`` is σ = N / (2√2) frames), between
    ``FLOOR`` and the ceiling ``max_crop``. Light smoothing removes only the fast shake, so its
    need measures how much room this passage's shake takes: calm passages get a small window
    (more of the picture shown), violent ones the room they need.

    Streaming: poses go in with :meth:`push`; frame i's budget is known once frame
    ``i + SPAN + 3 SIGMA`` (in frames) has arrived (``lookahead`` frames at most, as needs are
    worked out in batches), or at the end (``budgets(final=True)``). Memory is bounded by that
    span."""

    SPAN = 5.0  # s each side
    FACTOR = 2.5
    PERCENTILE = 90
    FLOOR = 0.02
    BATCH = 32  # needs worked out at once (vectorised)

    def __init__(self, kind: type[Transform], width: int, height: int, ceiling: float,
                 sigma_seconds: float, frames_per_second: float):
        self.kind, self.width, self.height, self.ceiling = kind, width, height, ceiling
        sigma = sigma_seconds * frames_per_second
        self.reach = max(1, math.ceil(3 * sigma))  # frames of the kernel each side
        offsets = np.arange(-self.reach, self.reach + 1)
        self.kernel = np.exp(-0.5 * (offsets / sigma) ** 2)
        self.span = max(1, round(self.SPAN * frames_per_second))
        # Needs are worked out BATCH frames at a time, once the kernel's reach has arrived.
        self.lookahead = self.span + self.reach + self.BATCH - 1
        self._poses: deque[np.ndarray] = deque()  # measured, from frame _first_pose on
        self._first_pose = 0
        self._needs: deque[float] = deque()  # light smoothing's need, from frame _first_need on
        self._first_need = 0
        self._pushed = 0
        self._next_budget = 0

    def push(self, pose: np.ndarray) -> None:
        self._poses.append(pose)
        self._pushed += 1
        if self._pushed - self._next_need() - self.reach >= self.BATCH:
            self._work_out_needs(self._pushed - self.reach)

    def budgets(self, final: bool = False) -> list[float]:
        """The budgets that have become known, in frame order (all of them when ``final``)."""
        if final:
            self._work_out_needs(self._pushed)
        known = self._next_need() if final else self._next_need() - self.span
        budgets = []
        while self._next_budget < known:
            index = self._next_budget
            low = max(index - self.span, self._first_need) - self._first_need
            high = min(index + self.span + 1, self._next_need()) - self._first_need
            window = np.fromiter((self._needs[k] for k in range(low, high)), float)
            budget = self.FACTOR * float(np.percentile(window, self.PERCENTILE))
            budgets.append(min(self.ceiling, max(self.FLOOR, budget)))
            self._next_budget += 1
        while self._needs and self._first_need < self._next_budget - self.span:
            self._needs.popleft()
            self._first_need += 1
        return budgets

    def _next_need(self) -> int:
        return self._first_need + len(self._needs)

    def _work_out_needs(self, end: int) -> None:
        """The light smoothing's need of frames up to ``end`` (exclusive), at the path's ends
        with the kernel cut to the frames there are."""
        start = self._next_need()
        if end <= start:
            return
        poses = np.array(self._poses)
        first = self._first_pose
        light = []
        for index in range(start, end):
            low, high = max(index - self.reach, 0), min(index + self.reach + 1, self._pushed)
            weights = self.kernel[low - index + self.reach: high - index + self.reach]
            light.append(weights @ poses[low - first: high - first] / weights.sum())
        warps = np.stack([self.kind.from_vector(poses[index - first]).params @
                          np.linalg.inv(self.kind.from_vector(smooth).params)
                          for index, smooth in zip(range(start, end), light)])
        with np.errstate(divide="ignore"):
            needs = 1.0 - 1.0 / needed_zoom(warps, self.width, self.height)
        self._needs.extend(needs.tolist())
        while self._poses and self._first_pose < end - self.reach:
            self._poses.popleft()
            self._first_pose += 1


def _warp(kind: type[Transform], measured: np.ndarray, desired: np.ndarray) -> np.ndarray:
    """The 3x3 matrix of ``pose @ inverse(desired)``, as the runner composes it."""
    return kind.from_vector(measured).params @ np.linalg.inv(kind.from_vector(desired).params)


class PathSmoother(Smoother):
    """Base of smoothers that turn the measured camera path into a desired one.

    Subclasses implement :meth:`prepare` (build the smoothing from ``self.props`` and the
    stream, return its lookahead), :meth:`smooth` and :meth:`smooth_finish` (the
    :class:`~stabflow.Smoother` contract on the unwrapped path, before the shared steps). They
    get ``strength`` (seconds; each subclass documents its meaning and default), ``blend``,
    ``max_shift``, ``max_angle``, ``max_crop``, ``tripod``, ``horizon_lock`` and ``reference``,
    and may read ``self.transform`` (the path's kind), ``self.bounds`` (the box ``max_shift``
    and ``max_angle`` put on corrections), ``self.window`` (the :class:`CropWindow`) and
    ``self.reference`` (the reference frame's pose) to build those limits into their smoothing.

    The reference frame's pose must be known before the first frame that needs it is
    released: with ``tripod`` or ``horizon_lock`` every pose is held until frame ``reference``
    arrives, which adds to the lookahead. Used on its own without ``start`` (tests, scripts),
    a smoother assumes a rigid path at 25 fps, as for a stream without a nominal rate; it
    needs the frame size, so ``start``, for ``max_crop``.
    """

    properties = (
        Property("strength", float, 1.0, "how long a motion must last to be kept, in seconds "
                 "(each smoother says how it reads it)", minimum=0.0, exclusive_minimum=True,
                 maximum=60.0),
        Property("blend", float, 1.0, "share of the smoothed path in the desired one: 1 fully "
                 "smoothed, 0 the measured path (no correction)", minimum=0.0, maximum=1.0),
        Property("max_shift", float, None, "largest correction (desired − measured) in x and "
                 "in y, px; null: unlimited", minimum=0.0, exclusive_minimum=True,
                 nullable=True),
        Property("max_angle", float, None, "largest correction of roll θ, degrees; null: "
                 "unlimited", minimum=0.0, exclusive_minimum=True, maximum=180.0, nullable=True),
        Property("max_crop", float, None, "share of the width and height corrections may cut: "
                 "they keep the centred window of (1 − max_crop) times the frame inside it, so "
                 "a compensator zooming by 1 / (1 − max_crop) shows no border; null: corrections "
                 "are not limited (borders may show)", minimum=0.0, exclusive_minimum=True,
                 maximum=0.5, nullable=True),
        Property("auto_crop", float, None, "seconds: the crop window changes over time, up "
                 "to max_crop: 2.5 × the crop that 9 frames in 10 within ±5 s need under a "
                 "Gaussian smoothing of this σ (vid.stab's smoothing=N at 30 fps: N / 85 s), "
                 "at least 0.02, so calm passages keep more of the picture; null: max_crop "
                 "throughout", minimum=0.0, exclusive_minimum=True, maximum=10.0,
                 nullable=True),
        Property("tripod", bool, False, "hold the pose of frame `reference` throughout: a "
                 "camera meant to be still (vid.stab's tripod)"),
        Property("horizon_lock", bool, False, "hold roll θ at frame `reference`'s"),
        Property("reference", int, 0, "frame (counted from 0) whose pose tripod holds and whose "
                 "roll horizon_lock holds; poses are held until it arrives", minimum=0),
    )

    # The base implements these the same way for every subclass: switching between two
    # smoothers keeps their values (strength, which each smoother reads its own way, is not).
    common = SHARED_STEPS

    def __init_subclass__(cls, **kwargs):
        """A subclass's own ``properties`` extend its base's: each one with the name of an
        inherited property replaces it in place (a default or documentation of its own), the
        others follow. So a smoother declares only what it adds and gets every shared one."""
        super().__init_subclass__(**kwargs)
        own = cls.__dict__.get("properties")
        if own is None:
            return
        mine = {prop.name: prop for prop in own}
        inherited = super(cls, cls).properties
        cls.properties = tuple(mine.pop(prop.name, prop) for prop in inherited) + \
            tuple(mine.values())

    @classmethod
    def check(cls, props: dict, given: frozenset) -> None:
        """Refuse what would have no effect: anything but blending when blend is 0, smoothing
        under tripod, horizon_lock under tripod, a reference neither of them uses, auto_crop
        without max_crop."""
        path = f"stages.{cls.kind}"
        idle = sorted(given - {"blend"}) if props["blend"] == 0 else []
        if idle:
            raise NoEffect(f"{path}.{idle[0]}", "has no effect with blend: 0", ("blend",))
        if props["tripod"]:
            idle = sorted(given - set(SHARED_STEPS))
            if idle:
                raise NoEffect(f"{path}.{idle[0]}", "has no effect with tripod: true",
                               ("tripod",))
            if props["horizon_lock"]:
                raise NoEffect(f"{path}.horizon_lock", "has no effect with tripod: true (it "
                               "holds roll too)", ("tripod",))
        elif "reference" in given and not props["horizon_lock"]:
            raise NoEffect(f"{path}.reference", "only applies to tripod or horizon_lock",
                           ("tripod", "horizon_lock"))
        if props["auto_crop"] is not None and props["max_crop"] is None:
            raise NoEffect(f"{path}.auto_crop", "needs max_crop (the largest crop it may "
                           "choose)", ("max_crop",))

    @classmethod
    def check_path(cls, props: dict, transform: type[Transform]) -> None:
        """Roll settings have no effect on a path without roll θ (checked at validation, and
        at ``start`` when used on its own)."""
        for key in ("horizon_lock", "max_angle"):
            if "theta" not in transform.components and props[key] not in (None, False):
                raise NoEffect(f"stages.{cls.kind}.{key}", f"has no effect on a "
                               f"{transform.kind} path (it has no roll θ)", ())

    def __init__(self, **props):
        super().__init__(**props)
        self.crop = self.props["max_crop"]
        self._ready = False

    def start(self, caps) -> None:
        super().start(caps)
        self._begin()

    @property
    def lookahead(self) -> int | None:
        """The smoothing's lookahead and the wait for the reference frame, whichever is longer
        (known once the stream is: used on its own, the smoother sets up on first use)."""
        if not self._ready:
            self._begin()
        return self._lookahead

    # -- what subclasses implement -----------------------------------------------------------

    def prepare(self) -> int | None:
        """Build the smoothing for this stream (``self.transform``, :meth:`frames`) and return the
        frames it looks ahead (None: the whole path). Not called with tripod."""
        raise NotImplementedError

    def smooth(self, pose: np.ndarray, reliable: bool) -> list[np.ndarray]:
        """Push one unwrapped pose; the smoothed poses released so far, in order."""
        raise NotImplementedError

    def smooth_finish(self) -> list[np.ndarray]:
        """The smoothed poses still held, at the end of the path."""
        return []

    # -- what they can use -------------------------------------------------------------------

    def frames(self, seconds: float) -> float:
        """``seconds`` in frames of the stream."""
        return seconds / (self.caps.video.seconds_per_frame if self.caps else 1.0 / 25)

    @property
    def window(self) -> CropWindow:
        """The crop window corrections stay inside (only with ``max_crop``)."""
        if self._window is None:
            raise ConfigError(f"stages.{self.kind}.max_crop", "needs the frame size: call "
                              "start(caps) before pushing poses")
        return self._window

    @property
    def reference(self) -> np.ndarray | None:
        """The reference frame's (unwrapped) pose, once it has arrived."""
        return self._reference

    # -- the Smoother contract ---------------------------------------------------------------

    def push(self, pose: np.ndarray, reliable: bool = True) -> list[np.ndarray]:
        if not self._ready:
            self._begin()
        pose = self._unwrapped(pose)
        if self._wants_reference and self._pushed == self.props["reference"]:
            self._reference = pose
        self._pushed += 1
        self._measured.append(pose)
        self._waiting.append((pose, reliable))
        if self._budget is not None:
            self._budget.push(pose)
        if self._wants_reference and self._reference is None:
            return []
        return self._release(self._drain())

    def finish(self) -> list[np.ndarray]:
        if not self._ready or not self._measured:
            return []
        if self._wants_reference and self._reference is None:
            raise ConfigError(f"stages.{self.kind}.reference", f"frame {self.props['reference']} "
                              f"is past the end of the path ({self._pushed} frames)")
        desired = self._drain()
        if not self.props["tripod"]:
            desired += self.smooth_finish()
        return self._release(desired, final=True)

    # -- inside ------------------------------------------------------------------------------

    def _begin(self) -> None:
        """Set up for the stream (or, used on its own, for a rigid path at 25 fps)."""
        self.transform = self.caps.transform if self.caps else RigidTransform
        components = self.transform.components
        self._theta = components.index("theta") if "theta" in components else None
        self.check_path(self.props, self.transform)
        self.bounds = self._bounds()
        self._window = self._budget = None
        if self.crop is not None and self.caps is not None:
            video = self.caps.video
            self._window = CropWindow(video.width, video.height, self.crop)
            if self.props["auto_crop"] is not None:
                self._budget = CropBudget(self.transform, video.width, video.height, self.crop,
                                          self.props["auto_crop"], 1.0 / video.seconds_per_frame)
        self._wants_reference = self.props["tripod"] or self.props["horizon_lock"]
        wait = self.props["reference"] if self._wants_reference else 0
        smoothing = 0 if self.props["tripod"] else self.prepare()
        budgeting = self._budget.lookahead if self._budget is not None else 0
        self._lookahead = None if smoothing is None else max(smoothing, wait, budgeting)
        self._reference = None
        self._pushed = 0
        self._previous_theta = 0.0
        self._measured: deque[np.ndarray] = deque()  # every pose not yet released
        self._waiting: deque[tuple[np.ndarray, bool]] = deque()  # not yet smoothed
        self._awaiting: deque[np.ndarray] = deque()  # auto_crop: smoothed, awaiting a budget
        self._budgets: deque[float] = deque()  # auto_crop: budgets, awaiting a smoothed pose
        self._ready = True

    def _bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Per component, the lowest and highest correction ``max_shift`` and ``max_angle``
        allow (±inf where unlimited)."""
        high = np.full(len(self.transform.components), np.inf)
        if self.props["max_shift"] is not None:
            high[:2] = self.props["max_shift"]
        if self.props["max_angle"] is not None:
            high[self._theta] = np.radians(self.props["max_angle"])
        return -high, high

    def _unwrapped(self, pose) -> np.ndarray:
        pose = np.array(pose, dtype=np.float64).reshape(len(self.transform.components))
        if self._theta is not None:
            pose[self._theta] = self._previous_theta + wrap_angle(pose[self._theta] -
                                                                  self._previous_theta)
            self._previous_theta = pose[self._theta]
        return pose

    def _drain(self) -> list[np.ndarray]:
        """Smooth the poses waiting (all of them once the reference, if needed, is known)."""
        smoothed = []
        while self._waiting:
            pose, reliable = self._waiting.popleft()
            smoothed += [self._reference] if self.props["tripod"] else self.smooth(pose, reliable)
        return smoothed

    def _release(self, smoothed: list[np.ndarray], final: bool = False) -> list[np.ndarray]:
        """The smoothed poses corrected, in order; with ``auto_crop`` each waits for its
        frame's crop window."""
        if self._budget is None:
            return [self._correct(self._measured.popleft(), np.array(pose, dtype=np.float64))
                    for pose in smoothed]
        self._awaiting.extend(np.array(pose, dtype=np.float64) for pose in smoothed)
        self._budgets.extend(self._budget.budgets(final))
        video = self.caps.video
        released = []
        while self._awaiting and self._budgets:
            window = CropWindow(video.width, video.height, self._budgets.popleft())
            released.append(self._correct(self._measured.popleft(), self._awaiting.popleft(),
                                          window))
        return released

    def _correct(self, measured: np.ndarray, desired: np.ndarray,
                 window: CropWindow | None = None) -> np.ndarray:
        """The shared steps, in order, from a smoothed pose to the released one."""
        if self.props["horizon_lock"]:
            desired[self._theta] = self._reference[self._theta]
        desired = measured + self.props["blend"] * (desired - measured)
        desired = measured + np.clip(desired - measured, *self.bounds)
        if self.crop is not None:
            desired = (window or self.window).fit(self.transform, measured, desired)
        if self._theta is not None:
            desired[self._theta] = wrap_angle(desired[self._theta])
        return desired
