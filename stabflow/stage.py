"""Stages: the swappable elements of a pipeline, and the one place their contracts are written.

Every stage class declares ``name``, ``kind``, ``description`` and ``properties`` once; that
declaration validates YAML, parses ``--set`` overrides, and feeds ``stabflow inspect`` and the docs.
Geometry follows :mod:`stabflow.geometry`: ``(x, y)`` points, full-resolution pixels, origin at
the frame centre.

Before the first frame every stage's ``start(caps)`` is called with the stream's
:class:`Caps` (size, rate, time base, pixel aspect, frame count, the camera path's transform kind).
Per frame, :meth:`stabflow.Analysis.step` does (the runner, the tests and the bench all call it)::

    proxy    = grey analysis frame (width ``analysis.width``), see :class:`Proxy`
    detected = features.detect(proxy)                   # on its own thread, ahead of match
    matches  = features.match(proxy, detected)          # Matches against frame t-1
    estimate = motion.estimate(matches, clusterer)      # MotionEstimate: frame t-1 -> t
    features.reset()                                    # at a cut: tracks restart
    features.reward(matches.ids[estimate.used], clusterer.trust_increment)
    path[t]  = estimate.transform @ path[t-1]           # accumulated camera motion

and the runner then smooths and renders::

    desired  = smoother.push(path[t].vector)            # delayed by smoother.lookahead frames
    frame    = compensator.compensate(picture, warp)    # warp = path[t] @ inverse(desired[t])
    frame    = fill.fill(frame, around)                 # where frame.uncovered: from neighbours

The camera path is of the motion model's transform kind (``motion.transform``: translation,
rigid, similarity, affine or homography, see :mod:`stabflow.geometry`) from end to end: a motion
model returning a transform outside its kind is an error, and a smoother must smooth every
component of that kind (``smoother.components``), which validation checks.

Kinds and their contracts:

``source``      ``open(path, video_only=False) -> reader``: a context manager with ``streams``
                (:class:`InputStreams`: the video stream's :class:`VideoStream` and the
                passthrough streams) that yields :class:`Frame` (decoded video) and, unless
                ``video_only``, opaque passthrough items (packets of other streams, each with
                ``stream_index`` naming its :class:`PassthroughStream`) in demux order.
``features``    ``detect(proxy) -> detected``: the work that needs no other frame (keypoints,
                descriptors); the runner calls it on a thread of its own, in frame order and
                ahead of ``match`` (at most ``analysis.queue`` frames, fewer where
                ``analysis.memory`` allows fewer), so it overlaps the sequential analysis
                (several frames at once if ``concurrent_detect``). It must not touch what
                ``match`` keeps. ``match(proxy, detected) -> Matches``: matches them to the
                previous frame's, tracks them with ids and trust.
                State: last frame's features and the trust table. ``reward(ids, amount)`` raises
                trust; ``reset()`` (scene cut) restarts every track at nominal trust under a new
                id. The first frame returns empty matches. ``orientation`` says whether matches
                carry feature orientations (else their angles are NaN).
``clusterer``   ``cluster(values (N, D), trust (N,)) -> Clustering``: picks the most trusted group.
                ``consensus(matches) -> (N,) bool or None``: a clusterer choosing on point
                geometry returns the matches following the dominant motion, which the motion
                models then trust instead of clustering values (None: they cluster values).
                Stateless apart from its seed; ``trust_increment`` says what a use is worth.
``motion``      ``estimate(matches, clusterer) -> MotionEstimate``: the frame-to-frame transform
                (previous -> current) of kind ``transform``, the features it used, and whether it
                can be trusted.
``smoother``    ``push(pose (C,), reliable) -> list of desired poses``, ``finish() -> rest``: poses
                are the accumulated path's ``vector`` (its components, ``caps.transform
                .components``, e.g. ``(x, y, θ)`` for rigid); desired poses come out in order,
                ``lookahead`` frames late (0: causal; ``None``: needs the whole path, so the runner
                analyses the clip first and renders it in a second pass). ``components`` says which
                components it can smooth (None: any).
``compensator`` ``compensate(picture, warp) -> Picture``: resamples every plane so the output at
                point p shows the input at ``warp(p)``; the picture returned has the input's
                size, planes, dtypes, depth and ``pix_fmt`` (``dataclasses.replace(picture,
                planes=...)`` keeps them). ``lookahead`` ``None`` (read after ``start``)
                asks for every frame's warp before the first frame: the runner then analyses
                the clip in a first pass, calling ``plan(warp)`` with each frame's warp in order
                and ``planned()`` after the last, then renders (framing that depends on the
                whole clip; keep what a frame needs, not the warps, so memory stays flat). It may post ``StageData`` with ``crop`` (share
                of each dimension cut by its zoom) and ``border`` (share of the output showing
                no input), which the run's summary aggregates. Where its output shows no input
                it says so (``uncovered``, with the map it resampled by, ``shown``), for the
                pipeline's fill.
``fill``        ``fill(picture, around) -> Picture``: gives the ``picture.uncovered`` pixels of a
                compensated picture their values (black, a blurred edge, the frames around it),
                the rest unchanged. ``around`` (:class:`Around`) holds the frame's input, the
                map its output was resampled by and the input frames within ``window`` frames
                on each side (set in ``start``; the runner holds them, within
                ``analysis.memory``), nearest first, never across a scene cut or an unreliable
                frame, each with its camera pose, and whether the frame before it ``follows``
                on the same stretch. It may post ``StageData`` with ``filled``
                (share of the output taken from other frames), which the summary aggregates.
``sink``        ``open(path, streams) -> writer`` with ``write(frame)``, ``passthrough(item)`` and
                ``close(complete)``: encodes :class:`Frame` s and remuxes the passthrough items
                into ``path`` (a temporary name the runner renames). ``streams`` is the
                source's :class:`InputStreams`, the only thing a sink learns of the input.
                ``check_output(path)``, called before any media is opened, refuses an output
                the sink cannot write as named (a UsageError saying what to set).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from .errors import StabflowError, StageError
from .geometry import RigidTransform, Transform, wrap_angle
from .media import InputStreams, Picture, Proxy, VideoStream
from .properties import Property, validate_properties

KINDS = ("source", "features", "clusterer", "motion", "smoother", "compensator", "fill", "sink")
KIND_TITLES = {
    "source": "Sources (decode)",
    "features": "Feature backends",
    "clusterer": "Clusterers",
    "motion": "Motion models",
    "smoother": "Smoothers",
    "compensator": "Compensators",
    "fill": "Fills (what the frame does not cover)",
    "sink": "Sinks (encode)",
}


class Stage:
    """Base of every stage. Subclasses set the class attributes and implement their kind's API.

    ``Stage(**props)`` validates the properties against the declaration; their values are in
    ``self.props``. ``post`` puts stage-specific data or warnings on the pipeline's bus.
    """

    name: ClassVar[str]
    kind: ClassVar[str]
    description: ClassVar[str]
    properties: ClassVar[tuple[Property, ...]] = ()
    example: ClassVar[str | None] = None
    # Properties a base class implements the same way for all its subclasses (PathSmoother's
    # shared steps): a pipeline switching between two stages keeps the values of those a base
    # of both declares here, and drops the rest (the old stage's own).
    common: ClassVar[tuple[str, ...]] = ()
    # Modules the stage imports at its first use rather than at start-up (they are slow to
    # import); a batch imports them once in the server its worker processes are forked from.
    lazy_imports: ClassVar[tuple[str, ...]] = ()
    # Properties this stage no longer has, and where what they did is set now: a pipeline file
    # still setting one is refused with that said.
    moved: ClassVar[dict[str, str]] = {}
    plugin: str | None = None  # the plugin that provides it, set by the runner for messages

    def __init__(self, **props: Any):
        self.props = validate_properties(self.properties, props, self.name, f"stage '{self.name}'",
                                         self.moved)
        self.check(self.props, frozenset(props))
        self.bus = None
        self.caps: Caps | None = None

    def start(self, caps: "Caps") -> None:
        """Called once per run before the first frame; stages that reason in pixels or seconds
        read ``caps`` (kept in ``self.caps``). Override to prepare, calling ``super().start``."""
        self.caps = caps

    @classmethod
    def check(cls, props: dict, given: frozenset) -> None:
        """What a single property's type and range cannot say: combinations, settings that
        would have no effect (``given`` holds the keys the user set), the encoder's abilities.
        Raise :class:`~stabflow.errors.ConfigError` naming the key; for a key without effect
        given others, :class:`~stabflow.errors.NoEffect` naming those too, so that an override
        of them drops the pipeline file's key instead of being refused. Runs at validation."""

    def post(self, message) -> None:
        """Publish a message on the bus the runner attached (dropped when used standalone)."""
        if self.bus is not None:
            self.bus.post(message)

    @classmethod
    def traits(cls) -> dict[str, str]:
        """What the kind's API lets the stage differ in (a feature backend's orientations),
        for ``stabflow inspect``: name -> a short sentence."""
        return {}

    def __repr__(self) -> str:
        return f"<{self.kind} {self.name} {self.props}>"

    def __str__(self) -> str:
        """How messages name the stage: ``motion stage 'rigid' (plugin 'rigid')``."""
        plugin = f" (plugin '{self.plugin}')" if self.plugin else ""
        return f"{self.kind} stage '{self.name}'{plugin}"


def call_stage(stage: Stage, when: str, method, *args, **kwargs):
    """Call into ``stage``; anything but a stabflow error is re-raised as a :class:`StageError`
    naming the stage, its plugin and ``when`` (``frame 12``, ``opening in.mp4``)."""
    try:
        return method(*args, **kwargs)
    except StabflowError:
        raise
    except Exception as error:
        raise StageError(f"{stage} failed at {when}: {type(error).__name__}: {error}") from error


@dataclass(frozen=True)
class Caps:
    """What every stage learns before the first frame: the video stream, the kind of transform
    the camera path is made of (the motion model's) and, when the smoother keeps its
    corrections inside a crop window, that window's crop (the smoother's ``crop``)."""

    video: VideoStream
    transform: type[Transform] = RigidTransform
    crop: float | None = None
    # The stream is read once, as it comes (a pipe, a URL, a device): no stage may ask for
    # the whole clip first (``lookahead`` None); one that plans looks ahead a bounded window.
    live: bool = False



@dataclass
class Matches:
    """Features of frame t matched to frame t-1 (N matches; coordinates as in geometry)."""

    ids: np.ndarray  # (N,) int64, track id of each feature (stable while it is tracked)
    prev_xy: np.ndarray  # (N, 2)
    curr_xy: np.ndarray  # (N, 2)
    prev_angle: np.ndarray  # (N,) radians, feature orientation; NaN when the backend has none
    curr_angle: np.ndarray  # (N,)
    trust: np.ndarray  # (N,) float
    detected: int = 0  # features found in frame t, matched or not

    @classmethod
    def empty(cls, detected: int = 0) -> "Matches":
        none = np.empty(0)
        return cls(np.empty(0, np.int64), np.empty((0, 2)), np.empty((0, 2)), none, none, none,
                   detected)

    def __len__(self) -> int:
        return len(self.ids)

    def subset(self, keep: np.ndarray) -> "Matches":
        """The matches where ``keep`` (an (N,) bool) is true. ``detected`` shrinks in the same
        proportion, so a frame whose matches were mostly dropped is not taken for a cut."""
        share = np.count_nonzero(keep) / len(self) if len(self) else 1.0
        return Matches(self.ids[keep], self.prev_xy[keep], self.curr_xy[keep],
                       self.prev_angle[keep], self.curr_angle[keep], self.trust[keep],
                       round(self.detected * share))

    @property
    def sift_me(self) -> np.ndarray:
        """``(N, 3)`` SIFT-ME vectors ``<β, ρ, α>``: orientation change wrapped to (-π, π],
        translation magnitude and direction."""
        beta = wrap_angle(self.curr_angle - self.prev_angle)
        delta = self.curr_xy - self.prev_xy
        rho = np.hypot(delta[:, 0], delta[:, 1])
        alpha = np.arctan2(delta[:, 1], delta[:, 0])
        return np.column_stack([beta, rho, alpha]) if len(self) else np.empty((0, 3))


@dataclass
class Clustering:
    """Result of a clusterer: the chosen cluster and its representative members."""

    members: np.ndarray  # (N,) bool, representative members of the best cluster (eq. 6)
    centroid: np.ndarray  # (D,) centroid of the best cluster
    membership: np.ndarray  # (N, k) membership of each value to each cluster, in [0, 1]
    best: int

    @classmethod
    def empty(cls, dims: int) -> "Clustering":
        """No values: no members, a zero centroid of ``dims`` dimensions."""
        return cls(np.zeros(0, bool), np.zeros(dims), np.zeros((0, 1)), 0)


@dataclass
class MotionEstimate:
    """Frame-to-frame motion (previous -> current) and how far to trust it.

    ``status`` is ``"ok"``, ``"weak"`` (too little evidence: ``transform`` is the safe fallback) or
    ``"cut"`` (a scene change: trust is reset, the path does not jump).
    """

    transform: Transform
    used: np.ndarray  # (N,) bool over the matches: features that carried the estimate
    status: str = "ok"
    reason: str = ""
    # (N,) int, or None where the model does not cluster: the cluster each match fell in at the
    # model's last clustering (0, 1, ...), -1 for a match no cluster held (left out before it)
    groups: np.ndarray | None = None

    @property
    def n_used(self) -> int:
        return int(np.count_nonzero(self.used))

    @property
    def reliable(self) -> bool:
        return self.status == "ok"

    @classmethod
    def fallback(cls, n: int, status: str, reason: str) -> "MotionEstimate":
        """No motion (the identity, which belongs to every kind), carried by no feature."""
        return cls(Transform(), np.zeros(n, bool), status, reason)


# Kind base classes: they carry ``kind`` and document the API; stages subclass exactly one.


class Source(Stage):
    kind = "source"

    def open(self, location, video_only: bool = False):
        """Open the input: a :class:`~stabflow.Location` (a file, standard input, a pipe, a
        URL, a device or a stream; ``os.fspath`` gives a file's path). A location that is not
        ``rereadable`` is opened once and read as it comes."""
        raise NotImplementedError


class Sink(Stage):
    kind = "sink"

    def check_output(self, location) -> None:
        """Refuse, before any media is opened, an output this sink cannot write as named (a
        name that gives no container, a container that cannot hold the codec): raise
        :class:`~stabflow.errors.UsageError` naming ``location`` (the output the user named,
        a :class:`~stabflow.Location`) and what to set. The default accepts any."""

    def open(self, location, streams: "InputStreams"):
        """Open the output: a :class:`~stabflow.Location`, a file's temporary file (renamed
        by the runner when complete) or standard output, a pipe or a URL, written as the
        frames come."""
        raise NotImplementedError


class FeatureBackend(Stage):
    kind = "features"
    # True when matches carry each feature's orientation (SIFT-ME's β); else their angles are
    # NaN and the motion models work from point geometry alone.
    orientation: ClassVar[bool] = False
    # True when ``detect`` keeps no state of its own, so the runner may detect several frames
    # at once on threads of their own (it does in the first pass of a two-pass run).
    concurrent_detect: ClassVar[bool] = False

    @classmethod
    def traits(cls) -> dict[str, str]:
        if cls.orientation:
            return {"orientation": "yes (matches carry each feature's orientation: SIFT-ME's β)"}
        return {"orientation": "no (motion models work from point geometry alone)"}

    def detect(self, proxy: Proxy) -> Any:
        """Frame-local work, run ahead on a thread of its own; its result is ``match``'s
        ``detected``. A backend with nothing frame-local returns None."""
        return None

    def match(self, proxy: Proxy, detected: Any) -> Matches:
        raise NotImplementedError

    def reward(self, ids: np.ndarray, amount: float) -> None:
        """Raise the trust of the features with these ids (they carried a global estimate)."""

    def reset(self) -> None:
        """Scene cut: restart the current features as new tracks at nominal trust."""


class Clusterer(Stage):
    kind = "clusterer"
    trust_increment: float = 1.0

    def cluster(self, values: np.ndarray, trust: np.ndarray) -> Clustering:
        raise NotImplementedError

    @staticmethod
    def prepared(values, trust) -> tuple[np.ndarray, np.ndarray]:
        """``cluster``'s arguments as ``(N, D)`` float64 values (a 1-D input is one column)
        and ``(N,)`` float64 trust."""
        values = np.asarray(values, dtype=np.float64)
        if values.ndim == 1:
            values = values[:, None]
        return values, np.asarray(trust, dtype=np.float64).reshape(-1)

    def consensus(self, matches: Matches) -> np.ndarray | None:
        """(N,) bool: the matches that follow the frame's dominant motion, chosen from their
        point geometry. None (the default): the clusterer works on values, and the motion
        models cluster orientation changes and offsets with :meth:`cluster` (the paper's way)."""
        return None


class MotionModel(Stage):
    kind = "motion"
    transform: ClassVar[type[Transform]] = RigidTransform  # the kind of every estimate

    def estimate(self, matches: Matches, clusterer: Clusterer) -> MotionEstimate:
        raise NotImplementedError


class Smoother(Stage):
    kind = "smoother"
    lookahead: int | None = 0
    components: ClassVar[tuple[str, ...] | None] = None  # what it can smooth; None: any
    # A crop-aware smoother keeps every correction inside the centred window of (1 - crop) times
    # the frame's width and height: the compensator can then zoom by 1 / (1 - crop) and show no
    # border. None: corrections are not limited.
    crop: float | None = None

    @classmethod
    def refuses(cls, transform: type[Transform]) -> tuple[str, ...]:
        """The components of ``transform`` this smoother cannot smooth."""
        if cls.components is None:
            return ()
        return tuple(c for c in transform.components if c not in cls.components)

    @classmethod
    def check_path(cls, props: dict, transform: type[Transform]) -> None:
        """What the kind of camera path (``transform``, the motion model's) makes meaningless
        in ``props``: raise :class:`~stabflow.errors.NoEffect` naming the key. Runs at
        validation, once the motion model is known."""

    def push(self, pose: np.ndarray, reliable: bool = True) -> list[np.ndarray]:
        raise NotImplementedError

    def finish(self) -> list[np.ndarray]:
        return []


class Compensator(Stage):
    kind = "compensator"
    lookahead: int | None = 0

    def observe(self, step) -> None:
        """Each analysed frame's :class:`~stabflow.AnalysisStep` (its matches and motion
        estimate), in frame order, before that frame is compensated (in the first pass of a
        two-pass run); most compensators have no use for it. Not called when rendering from a
        motion file, which holds no matches."""

    def correction(self, pose: Transform, desired: Transform) -> Transform:
        """A frame's compensating warp from its camera ``pose`` and the ``desired`` one (the
        output at p shows the input at ``warp(p)``): the pose composed with the inverse of the
        desired one, which eq. (9) is to first order. A compensator may form it otherwise
        (``warp``'s ``correction: printed``)."""
        return pose @ desired.inverse

    def plan(self, warp: Transform) -> None:
        """One frame's warp, in frame order, in the first pass (only when ``lookahead`` is
        None)."""

    def planned(self) -> None:
        """Every frame's warp has been planned; rendering starts next."""

    def compensate(self, picture: Picture, warp: Transform) -> Picture:
        raise NotImplementedError


class Fill(Stage):
    kind = "fill"
    #: Input frames on each side of the current one that :meth:`fill` is shown
    #: (:attr:`Around.neighbours`); set in ``start`` (from the stream's rate, say). 0: none.
    window: int = 0

    def fill(self, picture: Picture, around: "Around") -> Picture:
        """``picture`` with its ``uncovered`` pixels given values, the rest unchanged (the same
        size, planes and dtypes). Called for every frame, in order: ``uncovered`` is None for a
        frame that shows no border (return it as it is)."""
        raise NotImplementedError

    def hold(self, picture: Picture) -> Picture:
        """What the renderer keeps of an input frame's ``picture`` for the fills of the frames
        around it (their :attr:`Neighbour.picture`): the picture itself here. A fill that reads
        its neighbours at a reduced size returns a reduced copy (its planes' ``scales`` saying
        so): the window then holds, and counts in ``analysis.memory``, that copy besides the
        frames still to be rendered."""
        return picture


@dataclass(frozen=True)
class Neighbour:
    """An input frame near the one being filled: its index, its samples (possibly held at a
    reduced size: its planes' ``scales`` say so) and its camera pose (``path[index]``)."""

    index: int
    picture: Picture
    pose: Transform


@dataclass(frozen=True)
class Around:
    """What a :class:`Fill` knows of the frame it fills: its index, its input picture, the map
    from its output to that input (``shown``: the compensator's, zoom included), its camera
    pose, the :class:`Neighbour` s within the fill's window, nearest first, and whether the
    frame before it is on the same stretch of the path (``follows``: no scene cut, no
    unreliable motion between them; False for the first frame), so that what the output before
    it showed is of this scene."""

    index: int
    picture: Picture
    shown: Transform
    pose: Transform
    neighbours: tuple[Neighbour, ...] = ()
    follows: bool = True

    def to_neighbour(self, neighbour: Neighbour) -> Transform:
        """The map from this frame's output to ``neighbour``'s input: the scene point the output
        shows at p (``pose⁻¹ ∘ shown``, in the path's reference) as the neighbour's camera saw
        it (``neighbour.pose``). Exact for a distant or planar scene."""
        return neighbour.pose @ self._in_reference

    @functools.cached_property
    def _in_reference(self) -> Transform:
        """The map from this frame's output to the path's reference (computed once)."""
        return self.pose.inverse @ self.shown


@dataclass
class StageInfo:
    """A registered stage class and the plugin that provides it."""

    cls: type[Stage]
    plugin: str

    @property
    def name(self) -> str:
        return self.cls.name

    @property
    def kind(self) -> str:
        return self.cls.kind

    def describe(self) -> dict:
        return {
            "name": self.cls.name,
            "kind": self.cls.kind,
            "plugin": self.plugin,
            "description": self.cls.description,
            "properties": [prop.describe() for prop in self.cls.properties],
            "traits": self.cls.traits(),
            "example": self.cls.example,
        }
