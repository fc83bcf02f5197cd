"""A pipeline's stages for one run, and the per-frame calls into them: :class:`Chain`.

The chain is built fresh for a run (:meth:`Chain.from_pipeline`, or from stages built on their
own), started once for the stream (every stage's ``start(caps)``), then driven frame by frame:
the analysis step, the smoother's releases (:class:`CameraPath`) and the compensator's warp,
each output checked against its kind's contract and every failure named after its stage, its
plugin and the frame. The runner, the tests, the bench and ``stabflow plot`` all go through it,
so the chain they run is one chain::

    chain = Chain.from_pipeline(pipeline)
    chain.start(video)                          # a VideoStream: the stages learn the stream
    step = chain.analysis.step(proxy)           # the camera pose of a frame
    for wanted in camera.push(step.pose.vector, step.reliable):   # camera = chain.camera()
        picture = chain.compensate(frame, camera.warp(index))         # and filled

:class:`Renderer` holds the frames a fill's window needs around each one and compensates them
in order; :class:`Stabilizer` is the whole loop for one pass, frame in, frames out (the
runner's single pass).
"""

from __future__ import annotations

import dataclasses
from array import array
from collections import deque

import numpy as np

from .. import bus as messages
from ..config import ANALYSIS_PROPERTIES
from ..errors import StabflowError, StageError
from ..geometry import RigidTransform, Transform
from ..regions import Exclusion
from ..media import Frame, Picture, Proxy, VideoStream
from ..stage import Around, Caps, Neighbour, Stage, call_stage
from .analysis import DETECT_NOW, Analysis, AnalysisStep

ANALYSIS_KINDS = ("features", "clusterer", "motion")
PROXY_WIDTH = next(prop.default for prop in ANALYSIS_PROPERTIES if prop.name == "width")


class Chain:
    """``stages``: stage kind -> a built stage, any of the kinds (the analysis needs features,
    clusterer and motion; smoothing a smoother; compensating a compensator). ``settings``: the
    pipeline's ``analysis`` section (the proxy width, the excluded regions); ``transform``: the
    camera path's kind where no motion stage says it (a chain of a smoother alone, smoothing a
    motion file's path). ``side_by_side``: each compensated picture shows the input (left)
    beside the stabilized frame (right), twice as wide."""

    def __init__(self, stages: dict[str, Stage], settings: dict | None = None,
                 bus: messages.Bus | None = None, transform: type[Transform] | None = None,
                 exclude: Exclusion | None = None, side_by_side: bool = False):
        self.stages = dict(stages)
        self.side_by_side = side_by_side
        self.settings = dict(settings or {})
        self.bus = bus
        for stage in self.stages.values():
            stage.bus = bus
        if exclude is None and self.settings:
            exclude = Exclusion.from_analysis(self.settings)
        self.analysis = Analysis(*(self.stages[k] for k in ANALYSIS_KINDS), bus, exclude) \
            if all(k in self.stages for k in ANALYSIS_KINDS) else None
        motion = self.stages.get("motion")
        self.kind: type[Transform] = motion.transform if motion is not None else \
            transform or RigidTransform
        self.caps: Caps | None = None

    @classmethod
    def from_pipeline(cls, pipeline, bus: messages.Bus | None = None, sink: Stage | None = None,
                      side_by_side: bool = False, kinds=None,
                      transform: type[Transform] | None = None) -> "Chain":
        """Fresh instances of the stages of ``pipeline`` (a :class:`stabflow.Pipeline` or its
        config; ``kinds``: only these), each told the plugin it comes from; ``sink`` replaces
        the pipeline's sink."""
        config = getattr(pipeline, "config", pipeline)
        stages = {kind: sink if kind == "sink" and sink is not None else build(kind, stage)
                  for kind, stage in config.stages.items() if kinds is None or kind in kinds}
        return cls(stages, config.analysis, bus, transform, side_by_side=side_by_side)

    @property
    def proxy_width(self) -> int:
        """The width of the grey frames motion is measured on (``analysis.width``)."""
        return self.settings.get("width", PROXY_WIDTH)

    def start(self, video: VideoStream, live: bool = False) -> Caps:
        """Tell every stage the stream, once, before its first frame: the :class:`Caps` of the
        video, the camera path's kind, the crop-aware smoother's window and whether the stream
        is ``live`` (read once, as it comes)."""
        smoother = self.stages.get("smoother")
        self.caps = Caps(video, self.kind, smoother.crop if smoother is not None else None,
                         live)
        for stage in self.stages.values():
            call_stage(stage, "start", stage.start, self.caps)
        return self.caps

    def proxy(self, frame: Frame) -> Proxy:
        """The frame's grey proxy at the analysis width."""
        return Proxy.from_picture(frame.picture, self.proxy_width, frame.index)

    def step(self, proxy: Proxy, detected=DETECT_NOW, observe: bool = True) -> AnalysisStep:
        """The analysis step of a frame (:meth:`Analysis.step`); with ``observe``, the
        compensator is shown it (its matches and estimate) before the frame is compensated."""
        step = self.analysis.step(proxy, detected)
        if observe and "compensator" in self.stages:
            self.call("compensator", "observe", step.index, step)
        return step

    def camera(self, plan: bool = True) -> "CameraPath":
        """A new :class:`CameraPath` through this chain's smoother (``plan``: a compensator that
        asks for every warp first is shown each one as it is known)."""
        return CameraPath(self, plan)

    def smooth_path(self, path: np.ndarray, reliable=None) -> np.ndarray:
        """The desired path the smoother makes of a whole measured ``path`` ((N, C) poses of
        this chain's kind; ``reliable``: (N,) bool, default all), as a run's first pass does."""
        camera = self.camera(plan=False)
        reliable = np.ones(len(path), bool) if reliable is None else reliable
        for pose, trusted in zip(path, reliable):
            camera.push(pose, bool(trusted))
        camera.finish()
        return camera.desired.array()

    def warp(self, pose: np.ndarray, desired: np.ndarray) -> Transform:
        """The compensating warp of a frame (eq. 9) from its pose and desired pose, as the
        compensator forms it (:meth:`~stabflow.Compensator.correction`; without one, the pose
        composed with the inverse of the desired one); the output at p shows the input at
        ``warp(p)``."""
        pose, desired = self.kind.from_vector(pose), self.kind.from_vector(desired)
        compensator = self.stages.get("compensator")
        if compensator is None:
            return pose @ desired.inverse
        return call_stage(compensator, "correction", compensator.correction, pose, desired)

    def compensate(self, frame: Frame, warp: Transform, pose: Transform | None = None,
                   neighbours: tuple[Neighbour, ...] = (), follows: bool = True) -> Picture:
        """The frame's picture through the compensator and, where it leaves pixels uncovered,
        the fill (shown the frame's camera ``pose``, its ``neighbours`` and whether it
        ``follows`` the frame before on one stretch of the path), each output checked
        to be one the sink can encode: the input's size, planes, shapes and sample types (with
        ``side_by_side``, then put beside the input)."""
        compensator = self.stages["compensator"]
        picture = self.call("compensator", "compensate", frame.index, frame.picture, warp)
        _check_picture(compensator, frame, picture)
        fill = self.stages.get("fill")
        if fill is not None:
            around = Around(frame.index, frame.picture, picture.shown or warp,
                            pose if pose is not None else self.kind(), tuple(neighbours),
                            follows)
            picture = self.call("fill", "fill", frame.index, picture, around)
            _check_picture(fill, frame, picture)
        if self.side_by_side:
            planes = [np.hstack([a, b]) for a, b in zip(frame.picture.planes, picture.planes)]
            picture = dataclasses.replace(picture, planes=planes, width=2 * picture.width)
        return picture

    def call(self, kind: str, method: str, index: int, *args):
        """``stages[kind].method(*args)`` at frame ``index``: a failure names the stage."""
        stage = self.stages[kind]
        return call_stage(stage, f"frame {index}", getattr(stage, method), *args)


class CameraPath:
    """A run's camera path as it is measured and smoothed: each frame's pose goes in
    (:meth:`push`), the desired poses come out in frame order, the smoother's lookahead late,
    each checked (a list of finite poses of the path's size, never more than the frames it was
    given); with ``plan``, a compensator that asks for every warp first (``lookahead`` None) is
    shown each frame's warp as its desired pose is known (so is one that looks a bounded window
    ahead, a live stream's). Both paths are kept, C floats a frame each, for the run's
    summary."""

    def __init__(self, chain: Chain, plan: bool = True):
        self.chain = chain
        self.smoother = chain.stages["smoother"]
        size = len(chain.kind.components)
        self.measured, self.desired = Poses(size), Poses(size)
        self.reliable = array("b")  # per frame: whether its motion from the previous is
        compensator = chain.stages.get("compensator")
        self._planning = plan and compensator is not None and compensator.lookahead != 0

    def push(self, pose: np.ndarray, reliable: bool) -> list[np.ndarray]:
        """One frame's pose; the desired poses the smoother released."""
        self.measured.append(pose)
        self.reliable.append(bool(reliable))
        index = len(self.measured) - 1
        return self._take(self.chain.call("smoother", "push", index, pose, reliable), "push")

    def finish(self) -> list[np.ndarray]:
        """The path is complete: the smoother's last desired poses (every frame has one once
        this returns); a planning compensator is told the plan is complete."""
        released = self._take(self.chain.call("smoother", "finish", len(self.measured)),
                              "finish")
        if len(self.desired) != len(self.measured):
            raise StageError(f"{self.smoother}: released {len(self.desired)} poses for "
                             f"{len(self.measured)} frames")
        if self._planning:
            compensator = self.chain.stages["compensator"]
            call_stage(compensator, "planning", compensator.planned)
        return released

    def warp(self, index: int) -> Transform:
        """Frame ``index``'s compensating warp (its desired pose must be known)."""
        return self.chain.warp(self.measured[index], self.desired[index])

    def pose(self, index: int) -> Transform:
        """Frame ``index``'s measured camera pose, ``path[index]``."""
        return self.chain.kind.from_vector(self.measured[index])

    def joined(self, a: int, b: int) -> bool:
        """Whether frames ``a`` and ``b`` lie on one stretch of the path: every motion between
        them was reliable (no scene cut, no weak frame)."""
        low, high = min(a, b), max(a, b)
        return all(self.reliable[low + 1: high + 1])

    @property
    def waiting(self) -> int:
        """Frames pushed whose desired pose is not known yet."""
        return len(self.measured) - len(self.desired)

    def _take(self, released, method: str) -> list[np.ndarray]:
        holding = self.waiting
        if not isinstance(released, list) or len(released) > holding:
            got = f"{len(released)} poses" if isinstance(released, list) else repr(released)
            raise StageError(f"{self.smoother}: {method} returned {got} with {holding} frames "
                             "waiting")
        components = self.chain.kind.components
        for wanted in released:
            wanted = np.asarray(wanted, dtype=np.float64)
            if wanted.shape != (len(components),) or not np.all(np.isfinite(wanted)):
                raise StageError(f"{self.smoother}: released the pose {wanted.tolist()}; "
                                 f"expected {len(components)} finite values "
                                 f"({', '.join(components)})")
            index = len(self.desired)
            self.desired.append(wanted)
            if self._planning:
                self.chain.call("compensator", "plan", index, self.warp(index))
        return released


class Renderer:
    """The render loop: frames in, in order, whose warps are known; each compensated (and
    filled) once the ``window`` frames after it are in (the fill's, unless given: fewer where
    memory allows fewer), so the fill is shown the frames on both sides; :meth:`finish`
    renders the rest. Holds the ``window + 1`` frames not rendered yet (``ahead + 1`` for a
    compensator looking further ahead) and, for the fill, what it keeps of the window's
    (:meth:`Fill.hold`)."""

    def __init__(self, chain: Chain, camera: CameraPath, window: int | None = None,
                 ahead: int = 0):
        self.fill = chain.stages.get("fill")
        self.chain, self.camera = chain, camera
        self.window = (self.fill.window if self.fill is not None else 0) if window is None \
            else window
        # Frames pushed after a frame before it is rendered: the fill's window, or a planning
        # compensator's lookahead (a live stream's framing) where that is longer.
        self.ahead = max(self.window, ahead)
        self._waiting: deque[Frame] = deque()  # pushed, not rendered yet
        self._kept: deque[Neighbour] = deque()  # the window's frames, as the fill keeps them
        self._next = 0  # the next frame to render

    def push(self, frame: Frame) -> list[Frame]:
        """``frame`` (the one after the last pushed); the frames rendered, in order."""
        self._waiting.append(frame)
        picture = frame.picture
        if self.fill is not None and self.window:
            picture = call_stage(self.fill, f"frame {frame.index}", self.fill.hold, picture)
        self._kept.append(Neighbour(frame.index, picture, self.camera.pose(frame.index)))
        return self._rendered(frame.index - self.ahead)

    def finish(self) -> list[Frame]:
        return self._rendered(self._waiting[-1].index if self._waiting else -1)

    @property
    def held(self) -> int:
        """Frames held: those not rendered yet and those kept for the window."""
        return len(self._waiting) + len(self._kept)

    def _rendered(self, last: int) -> list[Frame]:
        done = []
        while self._next <= last:
            done.append(self._render(self._waiting.popleft()))
            self._next += 1
            while self._kept and self._kept[0].index < self._next - self.window:
                self._kept.popleft()
        return done

    def _render(self, frame: Frame) -> Frame:
        index, first = frame.index, self._kept[0].index
        neighbours = []
        for distance in range(1, self.window + 1):
            for other in (index - distance, index + distance):
                if first <= other <= self._kept[-1].index and self.camera.joined(index, other):
                    neighbours.append(self._kept[other - first])
        picture = self.chain.compensate(frame, self.camera.warp(index),
                                        self._kept[index - first].pose, tuple(neighbours),
                                        index > 0 and self.camera.joined(index - 1, index))
        return Frame(frame.index, frame.pts, frame.time_base, picture)


class Stabilizer:
    """The single-pass loop: frames in, in order, each analysed, its pose smoothed and, as the
    smoother releases desired poses, the frames they belong to rendered (:class:`Renderer`)
    and handed back (``lookahead`` frames late, and the fill's window); :meth:`finish` gives
    the rest. The chain must be started."""

    def __init__(self, chain: Chain, window: int | None = None):
        self.chain = chain
        self.camera = chain.camera()  # a compensator planning a bounded window ahead is shown it
        compensator = chain.stages.get("compensator")
        self.renderer = Renderer(chain, self.camera, window,
                                 compensator.lookahead if compensator is not None else 0)
        self.lookahead = chain.stages["smoother"].lookahead
        self._pending: deque[Frame] = deque()

    def push(self, frame: Frame, step: AnalysisStep | None = None) -> list[Frame]:
        """``frame`` (with its analysis ``step`` when it was analysed already, as the runner
        does with detection ahead on another thread); the frames finished, in order."""
        if step is None:
            step = self.chain.step(self.chain.proxy(frame))
        self._pending.append(frame)
        released = self._release(self.camera.push(step.pose.vector, step.reliable))
        if len(self._pending) > self.lookahead:
            raise StageError(f"{self.chain.stages['smoother']}: holds {len(self._pending)} "
                             f"frames, more than its lookahead of {self.lookahead}")
        return released

    def finish(self) -> list[Frame]:
        return self._release(self.camera.finish()) + self.renderer.finish()

    def _release(self, released: list) -> list[Frame]:
        done = []
        for _ in released:
            done += self.renderer.push(self._pending.popleft())
        return done


class Poses:
    """A growing (N, C) array of poses, stored flat: memory grows by C floats a frame."""

    def __init__(self, components: int):
        self.components = components
        self.values = array("d")

    def append(self, pose) -> None:
        self.values.extend(np.asarray(pose, dtype=np.float64).reshape(self.components))

    def __len__(self) -> int:
        return len(self.values) // self.components

    def __getitem__(self, index: int) -> np.ndarray:
        start = index * self.components
        return np.array(self.values[start: start + self.components])

    def array(self) -> np.ndarray:
        """The poses as an (N, C) array over the same memory (no copy: append no more)."""
        return np.frombuffer(self.values, dtype=np.float64).reshape(-1, self.components)


def build(kind: str, stage_config) -> Stage:
    """A fresh instance of a validated stage, told which plugin it comes from."""
    try:
        stage = stage_config.build()
    except StabflowError:
        raise
    except Exception as error:
        raise StageError(f"{kind} stage '{stage_config.info.name}' (plugin "
                         f"'{stage_config.info.plugin}') failed to start: "
                         f"{type(error).__name__}: {error}") from error
    stage.plugin = stage_config.info.plugin
    return stage


def _check_picture(compensator: Stage, frame: Frame, picture) -> None:
    """The compensator's output must be a picture the sink can encode: the input's size,
    planes, shapes and sample types (blamed on the compensator, not on the encoder)."""
    given = frame.picture
    if not isinstance(picture, Picture):
        raise StageError(f"{compensator}: returned {type(picture).__name__} at frame "
                         f"{frame.index}, not a Picture")
    same = (picture.width, picture.height, len(picture.planes)) == \
        (given.width, given.height, len(given.planes)) and all(
            isinstance(out, np.ndarray) and out.shape == plane.shape and out.dtype == plane.dtype
            for out, plane in zip(picture.planes, given.planes))
    if not same:
        describe = lambda p: ", ".join(  # noqa: E731
            f"{getattr(a, 'shape', '?')} {getattr(a, 'dtype', type(a).__name__)}" for a in p.planes)
        raise StageError(f"{compensator}: returned a {picture.width}x{picture.height} picture "
                         f"with planes [{describe(picture)}] at frame {frame.index} for a "
                         f"{given.width}x{given.height} input with planes [{describe(given)}]")
