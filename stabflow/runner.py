"""The pipeline runner: decode -> analyse -> smooth -> compensate -> encode, streaming.

Decode and encode run in their own threads behind bounded queues, so both cores work and memory
is bounded by the queues and the smoother's lookahead, never by the video's length. A third
thread makes each frame's proxy and runs the feature backend's frame-local ``detect``, so that
work overlaps decoding and the sequential analysis of the frames before it; it runs at a lower
priority, so that it takes the encoder's idle moments rather than its cores. A smoother
with ``lookahead = None`` needs the whole camera path: the runner then analyses the clip in a
first pass, keeping only the path (three floats a frame), and renders in a second pass.

What the runner holds of decoded pictures is bounded in bytes, not frames (:class:`FrameBudget`,
``analysis.memory``): a queue takes fewer frames the larger they are, and a smoother whose
lookahead would hold more than the budget allows gets two passes instead (the clip is decoded
twice; nothing but the path is kept in between). The first pass of a two-pass run queues only
the proxies, not the frames.
"""

from __future__ import annotations

import dataclasses
import os
import queue
from array import array
import sys
import threading
import time
from collections import deque
from concurrent.futures import Future, ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from threadpoolctl import threadpool_limits

from . import bus as messages
from .config import PipelineConfig, build_config, load_pipeline
from .analysis import Analysis
from .records import PipelineInfo, RunSummary
from .regions import Exclusion
from .files import check_name, discard, publish, temporary_path
from .motion import Motion
from .errors import MediaError, StabflowError, StageError, Stopped, UsageError, check_stop
from .geometry import Transform
from .stage import Caps, Frame, Picture, Proxy, Stage, VideoStream, call_stage

_END = object()
#: Frames detected at once in the first pass of a two-pass run (no encoder runs then), for a
#: backend whose ``detect`` may run concurrently; at most the number of cores.
DETECT_WORKERS = 2
MIB = 1 << 20


@dataclass(frozen=True)
class FrameBudget:
    """The bytes of decoded pictures a run may hold (``analysis.memory`` MiB), and their shares:
    each queue between the run's threads up to :attr:`queue` bytes (an eighth; an empty queue
    takes one item however large, so frames larger than that pass one at a time), and the
    smoother's lookahead up to :attr:`lookahead` (half). Besides, each thread holds the item it
    works on. A single-pass run holds at most three queues and the lookahead: the budget. In a
    two-pass run the first pass queues frames in one queue and proxies in the other, the second
    pass frames in two queues.

    At the default 64 MiB a queue takes the ``analysis.queue`` frames (8) up to 960x720
    yuv420p, two 1080p frames (3 MiB each), one 4K frame (12 MiB); a lookahead of 48 frames
    stays in one pass up to 720x576, at 1080p it takes two passes."""

    total: int

    @classmethod
    def from_analysis(cls, analysis: dict) -> "FrameBudget":
        return cls(max(1, round(analysis["memory"] * MIB)))

    @property
    def queue(self) -> int:
        return self.total // 8

    @property
    def lookahead(self) -> int:
        return self.total // 2

    def holds_lookahead(self, lookahead: int, frame_bytes: int) -> bool:
        """Whether ``lookahead`` frames of ``frame_bytes`` each, and the one being analysed,
        fit in the lookahead's share."""
        return (lookahead + 1) * frame_bytes <= self.lookahead


def picture_bytes(picture: Picture) -> int:
    """The bytes of a picture's samples (its planes' ``nbytes``)."""
    return sum(int(plane.nbytes) for plane in picture.planes)


def held_bytes(item) -> int:
    """The bytes of decoded pictures a queued item holds: a frame's samples; a detected frame's
    proxy, and its frame's samples when it keeps them; nothing for another item (a passthrough
    packet, compressed)."""
    if isinstance(item, Frame):
        return picture_bytes(item.picture)
    if isinstance(item, _Detected):
        frame = picture_bytes(item.frame.picture) if item.frame is not None else 0
        return frame + int(item.proxy.image.nbytes)
    return 0


@dataclass
class _Detected:
    """A decoded frame with its proxy and what the feature backend detected on it; ``frame`` is
    None in the first pass of a two-pass run, which needs only the proxy."""

    frame: Frame | None
    proxy: Proxy
    features: Any
    pts: int | None = None  # the frame's, kept when the frame is not


class Pipeline:
    """A validated pipeline, ready to run on any number of inputs."""

    def __init__(self, config: PipelineConfig):
        self.config = config

    @classmethod
    def from_yaml(cls, path=None, overrides=(), plugins=()) -> "Pipeline":
        """Load a pipeline file (``None``: the default pipeline) with ``key=value`` overrides."""
        return cls(load_pipeline(path, overrides, plugins))

    @classmethod
    def from_dict(cls, raw: dict, plugins=()) -> "Pipeline":
        return cls(build_config(raw, source=None, extra_plugins=plugins))

    def build(self, kind: str) -> Stage:
        """A fresh instance of the pipeline's stage of ``kind``, usable on its own."""
        return self.config.stages[kind].build()

    def run(self, input=None, output=None, *, overwrite: bool = False,
            bus: messages.Bus | None = None, side_by_side: bool = False,
            stop: threading.Event | None = None, **overrides) -> RunSummary:
        """Stabilize ``input`` into ``output``. ``overrides`` are YAML paths, e.g.
        ``run(a, b, **{"smoother.q_x": 0.1})``. ``side_by_side``: the output shows the input
        (left) beside the stabilized frame (right), twice as wide, to compare them. ``stop``: a
        :class:`threading.Event` (in a signal handler, a :class:`~stabflow.errors.StopFlag`);
        once it is set, from any thread, the run ends at its next frame, writes nothing and
        raises :class:`~stabflow.errors.Stopped`."""
        config = self.config.with_overrides(overrides) if overrides else self.config
        source = Path(input) if input is not None else config.input
        target = Path(output) if output is not None else config.output
        if source is None:
            raise UsageError("no input: give -i/--input or 'input:' in the pipeline")
        if target is None:
            raise UsageError("no output: give -o/--output or 'output:' in the pipeline")
        check_paths(source, target, overwrite)
        return _Run(config, source, target, bus or messages.Bus(),
                    side_by_side=side_by_side, stop=stop).execute()

    def frames(self, input, *, bus: messages.Bus | None = None):
        """The stabilized frames of ``input``, in order, as :class:`~stabflow.Frame` s (index,
        pts, time base and the picture's planes, as the sink would encode them): for embedding
        stabflow in other tools; no file is written. Leaving the loop early stops the run."""
        source = Path(input)
        check_source(source)
        handoff: queue.Queue = queue.Queue(maxsize=2)
        sink = _HandoffSink(handoff)
        failure: list[BaseException] = []

        def work():
            try:
                _Run(self.config, source, None, bus or messages.Bus(), sink=sink).execute()
            except BaseException as error:  # handed to the consumer
                failure.append(error)
            finally:
                _put_unless(handoff, _END, sink.stopped)

        thread = threading.Thread(target=work, daemon=True, name="stabflow-frames")
        thread.start()
        try:
            while (frame := handoff.get()) is not _END:
                yield frame
        finally:  # also when the consumer leaves early: the run stops at its next frame
            sink.stopped.set()
            thread.join()
        if failure:
            raise failure[0]

    def analyze(self, input, output=None, *, overwrite: bool = False,
                bus: messages.Bus | None = None, stop: threading.Event | None = None) -> Motion:
        """Measure ``input``'s camera motion (the analysis stages only: nothing is smoothed or
        rendered) and, with ``output``, write it as a motion file (:mod:`stabflow.motion`).
        ``stop`` as for :meth:`run`."""
        source = Path(input)
        check_source(source)
        if output is not None:
            _check_target(source, Path(output), overwrite)
        motion = _Run(self.config, source, None, bus or messages.Bus(), stop=stop).measure()
        if output is not None:
            motion.write(output)
        return motion

    def render(self, input, motion, output, *, overwrite: bool = False,
               bus: messages.Bus | None = None, stop: threading.Event | None = None,
               **overrides) -> RunSummary:
        """Stabilize ``input`` into ``output`` from a measured ``motion`` (a
        :class:`~stabflow.motion.Motion` or a motion file) with this pipeline's smoother and
        compensator: the analysis is not run again. ``stop`` as for :meth:`run`."""
        from . import motion as motions

        config = self.config.with_overrides(overrides) if overrides else self.config
        source, target = Path(input), Path(output)
        check_paths(source, target, overwrite)
        if not isinstance(motion, Motion):
            video = video_stream(config, source)
            motion = motions.read(motion, (video.width, video.height))
        return _Run(config, source, target, bus or messages.Bus(), motion,
                    stop=stop).execute()


def video_stream(config: PipelineConfig, source: Path) -> VideoStream:
    """What the pipeline's source stage says of the video (size, rate, ...), before any frame."""
    check_source(source)
    stage = config.stages["source"].build()
    with call_stage(stage, f"opening {source}", stage.open, source, True) as reader:
        return reader.streams.video


def check_source(source: Path) -> None:
    """An input that cannot be read is refused before anything is opened."""
    if not source.exists():
        raise MediaError(f"{source}: no such file")
    if source.is_dir():
        raise MediaError(f"{source}: is a directory, not a video file")
    if source.stat().st_size == 0:
        raise MediaError(f"{source}: is empty")


def _check_target(source: Path, target: Path, overwrite: bool) -> None:
    check_name(target)
    if target.exists() and target.resolve() == source.resolve():
        raise MediaError(f"{target}: output is the input; choose another output path")
    if target.is_dir():
        raise MediaError(f"{target}: output is a directory; give a file name")
    if target.exists() and not overwrite:
        raise MediaError(f"{target}: already exists (use --overwrite to replace it)")
    if not target.parent.exists():
        raise MediaError(f"{target.parent}: output directory does not exist")


def check_paths(source: Path, target: Path, overwrite: bool) -> None:
    """Refuse, before anything is opened, every input/output combination that would lose data."""
    check_source(source)
    _check_target(source, target, overwrite)


def _put_unless(handoff: queue.Queue, item, stopped: threading.Event) -> None:
    while not stopped.is_set():
        try:
            handoff.put(item, timeout=0.1)
            return
        except queue.Full:
            continue
    if item is not _END:
        raise Stopped("the consumer of Pipeline.frames left the loop")


class _HandoffSink(Stage):
    """The sink of :meth:`Pipeline.frames`: each encoded-to-be frame goes to the consumer."""

    name, kind, description = "frames", "sink", "frames handed to Pipeline.frames' consumer"

    def __init__(self, handoff: queue.Queue):
        super().__init__()
        self.handoff = handoff
        self.stopped = threading.Event()

    def open(self, path, streams):
        return self

    def write(self, frame: Frame) -> None:
        _put_unless(self.handoff, frame, self.stopped)

    def passthrough(self, item) -> None:
        """Other streams' packets have no place in a frame iterator."""

    def close(self, complete: bool) -> None:
        """Nothing to finish: the frames were handed over as they came."""


def _beside(left: Picture, right: Picture) -> Picture:
    """The two pictures next to each other, plane by plane: twice as wide."""
    planes = [np.hstack([a, b]) for a, b in zip(left.planes, right.planes)]
    return dataclasses.replace(right, planes=planes, width=2 * right.width)


class _Run:
    def __init__(self, config: PipelineConfig, source: Path, target: Path | None,
                 bus: messages.Bus, motion: Motion | None = None, sink: Stage | None = None,
                 side_by_side: bool = False, stop: threading.Event | None = None):
        self.config = config
        self.stop = stop
        self.side_by_side = side_by_side  # the output shows the input beside the stabilized
        self.motion = motion  # rendering from a measured motion: no analysis
        self.source_path, self.target = source, target
        self.bus = bus
        self.stages: dict[str, Stage] = {}
        for kind, stage_config in config.stages.items():
            self.stages[kind] = sink if kind == "sink" and sink is not None else \
                _build(kind, stage_config)
            self.stages[kind].bus = bus
        self.analysis = Analysis(*(self.stages[k] for k in ("features", "clusterer", "motion")),
                                 bus, Exclusion.from_analysis(config.analysis))
        self.warnings: list[str] = []
        self._framing = _Framing()
        self.budget = FrameBudget.from_analysis(config.analysis)
        self._started = False
        self._two_pass = False  # decided once the stages have started and a frame is decoded
        self._detect_seconds = 0.0  # spent in _detect, on the detect thread(s)
        self._detect_lock = threading.Lock()

    # -- the two shapes of a run ------------------------------------------------------------

    def execute(self) -> RunSummary:
        collect = lambda message: self.warnings.append(message.text)  # noqa: E731
        self.bus.subscribe(collect, messages.Warning)
        self.bus.subscribe(self._framing.collect, messages.StageData)
        try:
            with _one_thread_per_library_call():
                return self._execute()
        finally:
            self.bus.unsubscribe(collect)
            self.bus.unsubscribe(self._framing.collect)

    def _execute(self) -> RunSummary:
        started = time.perf_counter()
        temporary = None if self.target is None else _temporary_path(self.target)
        try:
            info, path, desired, frames, analysis_seconds = self._first_pass(temporary)
            if info.two_pass:
                frames = self._render(temporary, path, desired)
            check_stop(self.stop)  # asked to stop after the last frame: still nothing written
            if temporary is not None:
                publish(temporary, self.target)
        except BaseException as error:
            if temporary is not None:
                discard(temporary)
            if isinstance(error, Exception):
                self.bus.post(messages.Error("runner", str(error)))
            raise
        seconds = time.perf_counter() - started
        self.bus.post(messages.EndOfStream("runner", frames))
        summary = RunSummary(str(self.source_path), str(self.target), frames, seconds,
                             frames / seconds if seconds else 0.0,
                             len(path) / analysis_seconds if analysis_seconds else 0.0,
                             self.analysis.weak, self.analysis.cuts, list(self.warnings),
                             *self._framing.summary(), self.analysis.kind.components,
                             info.latency, path, desired)
        self.config.plugins.call("stabflow_finish_pipeline", info=info, summary=summary)
        return summary

    def _first_pass(self, temporary: Path):
        """Analyse the clip (and render it, in a single-pass run): the pipeline's info, the
        path, the desired path, the frames written (None when a render pass is to follow) and
        the analysis time. The reader is gone when this returns: PyAV frees a decoder (its
        threads' pictures, some 30 MiB at 1080p) only with the last reference to it, which must
        not last into the second pass."""
        if self.motion is not None:
            return self._from_motion()
        with self._open_source() as reader:
            items = _Peeked(reader)
            self._two_pass = self._needs_two_passes(items.frame_bytes)
            info = PipelineInfo(self.source_path, self.target,
                                {k: s.name for k, s in self.stages.items()}, self._two_pass,
                                None if self._two_pass else self.stages["smoother"].lookahead)
            self.config.plugins.call("stabflow_start_pipeline", info=info)
            if self._two_pass:
                path, desired, analysis_seconds = self._analyse_only(items)
                return info, path, desired, None, analysis_seconds
            return (info, *self._single_pass(items, temporary))

    def _needs_two_passes(self, frame_bytes: int) -> bool:
        """Whether the whole path must be known before the first frame is rendered, or the
        smoother's lookahead would hold more frames of ``frame_bytes`` than the budget allows
        (read after the stages have started: a stage may decide from the stream's caps)."""
        lookahead = self.stages["smoother"].lookahead
        if lookahead is None or self.stages["compensator"].lookahead is None:
            return True
        return not self.budget.holds_lookahead(lookahead, frame_bytes)

    def _single_pass(self, reader: "_Peeked", temporary: Path):
        smoother = self.stages["smoother"]
        analysis_seconds = 0.0
        components = len(self.analysis.kind.components)
        path, desired = _Poses(components), _Poses(components)
        pending: deque[tuple[Frame, Transform]] = deque()
        with _Encoder(self, reader, temporary) as encoder:
            progress = _Progress(self.bus, reader.streams.video.frames, "render", self.stop)

            def render(released) -> None:
                self._check_release(released, len(pending))
                for wanted in released:
                    frame, pose_then = pending.popleft()
                    desired.append(wanted)
                    encoder.put(self._compensate(frame, pose_then, wanted))
                    progress.step()

            for item in self._detected(reader):
                if not isinstance(item, _Detected):
                    encoder.put(item)
                    continue
                tick = time.perf_counter()
                step = self.analysis.step(item.proxy, item.features)
                self._call("compensator", self.stages["compensator"].observe, step.index, step)
                pose = step.pose.vector
                path.append(pose)
                pending.append((item.frame, step.pose))
                released = self._call("smoother", smoother.push, item.frame.index, pose,
                                      step.reliable)
                analysis_seconds += time.perf_counter() - tick
                render(released)
                if len(pending) > smoother.lookahead:
                    raise StageError(f"{smoother}: holds {len(pending)} frames, more than its "
                                     f"lookahead of {smoother.lookahead}")
            render(self._call("smoother", smoother.finish, len(path)))
            if pending:
                raise StageError(f"{smoother}: released {len(desired)} poses for "
                                 f"{len(path)} frames")
        return (path.array(), desired.array(), len(desired),
                analysis_seconds + self._detect_seconds)

    def _analyse_only(self, reader: "_Peeked"):
        """The first pass of a two-pass run: the camera path and the desired one, no output.
        A smoother with a lookahead releases as it goes; one without releases at the end."""
        started = time.perf_counter()
        components = len(self.analysis.kind.components)
        path, desired = _Poses(components), _Poses(components)
        progress = _Progress(self.bus, reader.streams.video.frames, "analyse", self.stop)
        for item in self._detected(reader):
            if not isinstance(item, _Detected):
                continue  # passthrough packets are copied in the second pass
            step = self.analysis.step(item.proxy, item.features)
            self._call("compensator", self.stages["compensator"].observe, step.index, step)
            self._smooth(path, desired, step.pose.vector, step.reliable)
            progress.step()
        return self._smoothed(path, desired) + (time.perf_counter() - started,)

    def _smooth(self, path: "_Poses", desired: "_Poses", pose: np.ndarray,
                reliable: bool) -> None:
        """One pose of the path through the smoother, in the first pass of two."""
        path.append(pose)
        released = self._call("smoother", self.stages["smoother"].push, len(path) - 1, pose,
                              reliable)
        self._check_release(released, len(path) - len(desired))
        self._plan(path, desired, released)

    def _smoothed(self, path: "_Poses", desired: "_Poses") -> tuple[np.ndarray, np.ndarray]:
        """The smoother's last poses and the compensator's plan: the path and the desired one."""
        smoother = self.stages["smoother"]
        released = self._call("smoother", smoother.finish, len(path))
        self._check_release(released, len(path) - len(desired))
        self._plan(path, desired, released)
        if len(desired) != len(path):
            raise StageError(f"{smoother}: returned {len(desired)} poses for {len(path)} frames")
        compensator = self.stages["compensator"]
        if compensator.lookahead is None:
            call_stage(compensator, "planning", compensator.planned)
        return path.array(), desired.array()

    def _from_motion(self):
        """The first pass when rendering from a measured motion: the stream is checked against
        it, its path goes through the smoother; no frame is analysed (two passes, always)."""
        motion = self.motion
        with self._open_source() as reader:
            video = reader.streams.video
            if (video.width, video.height) != (motion.width, motion.height):
                raise MediaError(f"{self.source_path}: is {video.width}x{video.height}, the "
                                 f"motion was measured on {motion.width}x{motion.height}")
        if motion.kind is not self.analysis.kind:
            raise UsageError(f"the motion is {motion.kind.kind}, the pipeline's motion model "
                             f"measures {self.analysis.kind.kind}: its smoother and "
                             f"compensator expect that kind")
        self._two_pass = True
        info = PipelineInfo(self.source_path, self.target,
                            {k: s.name for k, s in self.stages.items()}, True, None)
        self.config.plugins.call("stabflow_start_pipeline", info=info)
        components = len(motion.kind.components)
        path, desired = _Poses(components), _Poses(components)
        for pose, reliable in zip(motion.path(), motion.reliable()):
            self._smooth(path, desired, pose, reliable)
        return (info, *self._smoothed(path, desired), None, 0.0)

    def measure(self):
        """Analyse the clip only: its motion, frame by frame, keyed by pts."""
        with self._open_source() as reader:
            video = reader.streams.video
            measured = Motion(self.analysis.kind, video.width, video.height, video.fps,
                              video.time_base, settings=self.config.settings_digest())
            self._two_pass = True  # only the proxies are kept
            progress = _Progress(self.bus, video.frames, "analyse", self.stop)
            for item in self._detected(reader):
                if not isinstance(item, _Detected):
                    continue
                step = self.analysis.step(item.proxy, item.features)
                estimate = step.estimate
                if estimate is None:
                    measured.append(item.pts, Transform(), "ok", len(step.matches), 0)
                else:
                    measured.append(item.pts, estimate.transform, estimate.status,
                                    len(step.matches), estimate.n_used)
                progress.step()
        return measured

    def _plan(self, path: "_Poses", desired: "_Poses", released: list) -> None:
        """Record the released desired poses and show a planning compensator their warps."""
        compensator, kind = self.stages["compensator"], self.analysis.kind
        for wanted in released:
            index = len(desired)
            desired.append(wanted)
            if compensator.lookahead is None:
                warp = kind.from_vector(path[index]) @ kind.from_vector(wanted).inverse
                self._call("compensator", compensator.plan, index, warp)

    def _render(self, temporary: Path, path: np.ndarray, desired: np.ndarray) -> int:
        kind = self.analysis.kind
        warp = lambda t: kind.from_vector(path[t]) @ kind.from_vector(desired[t]).inverse  # noqa
        written = 0
        # The analysis pass already reported what the source found; decode quietly this time.
        with self._open_source(quiet=True) as reader:
            with _Encoder(self, reader, temporary) as encoder:
                progress = _Progress(self.bus, len(path), "render", self.stop)
                for item in _Pump(reader, self._queue(), "decode"):
                    if not isinstance(item, Frame):
                        encoder.put(item)
                        continue
                    if item.index >= len(path):
                        raise MediaError(f"{self.source_path}: decoded more frames the second "
                                         f"time ({item.index + 1}) than the first ({len(path)})"
                                         if self.motion is None else
                                         f"{self.source_path}: has more frames than the motion "
                                         f"({len(path)})")
                    if self.motion is not None:
                        self._check_pts(item)
                    encoder.put(self._warp(item, warp(item.index)))
                    item = None  # not kept while the next frame decodes
                    written += 1
                    progress.step()
        if written != len(path):
            raise MediaError(f"{self.source_path}: decoded {written} frames the second time, "
                             f"{len(path)} the first" if self.motion is None else
                             f"{self.source_path}: has {written} frames, the motion {len(path)}")
        return written

    def _check_pts(self, frame: Frame) -> None:
        """Rendering from a motion: each frame is the one the motion was measured on."""
        expected = self.motion.pts[frame.index]
        if expected is not None and frame.pts != expected:
            raise MediaError(f"{self.source_path}: frame {frame.index} has pts {frame.pts}, the "
                             f"motion's has {expected}: it was measured on another video")

    def _open_source(self, quiet: bool = False):
        source = self.stages["source"]
        source.bus = None if quiet else self.bus
        reader = call_stage(source, f"opening {self.source_path}", source.open, self.source_path)
        if not self._started:  # the stages learn the stream once, before its first frame
            self._started = True
            caps = Caps(reader.streams.video, self.analysis.kind, self.stages["smoother"].crop)
            for stage in self.stages.values():
                call_stage(stage, "start", stage.start, caps)
        return reader

    def _check_release(self, released, holding: int) -> None:
        """A smoother releases a list of finite poses of the path's size, never more than the
        frames it was given."""
        smoother = self.stages["smoother"]
        if not isinstance(released, list) or len(released) > holding:
            got = f"{len(released)} poses" if isinstance(released, list) else repr(released)
            raise StageError(f"{smoother}: push returned {got} with {holding} frames waiting")
        size = len(self.analysis.kind.components)
        for pose in released:
            pose = np.asarray(pose, dtype=np.float64)
            if pose.shape != (size,) or not np.all(np.isfinite(pose)):
                raise StageError(f"{smoother}: released the pose {pose.tolist()}; expected "
                                 f"{size} finite values "
                                 f"({', '.join(self.analysis.kind.components)})")

    # -- per-frame work ----------------------------------------------------------------------

    def _queue(self) -> "_Queue":
        """A queue between two of the run's threads: ``analysis.queue`` items, the budget's
        share of bytes."""
        return _Queue(self.config.analysis["queue"], self.budget.queue)

    def _detected(self, reader) -> _Pump:
        """The reader's items, each frame as :class:`_Detected`: decoding and detection run on
        threads of their own, each a queue ahead of the next."""
        workers = 1
        if self._two_pass and self.stages["features"].concurrent_detect:
            workers = max(1, min(DETECT_WORKERS, os.cpu_count() or 1))  # no encoder to share with
        return _Pump(_Pump(reader, self._queue(), "decode"), self._queue(), "detect",
                     self._detect, yielding=True, workers=workers)

    def _detect(self, frame: Frame) -> _Detected:
        """The frame-local part of the analysis; the detect thread runs it ahead of the step.
        The first pass of a two-pass run lets the frame go here (it renders in the second)."""
        started = time.perf_counter()
        proxy = Proxy.from_picture(frame.picture, self.config.analysis["width"], frame.index)
        found = self.analysis.detect(proxy)
        with self._detect_lock:
            self._detect_seconds += time.perf_counter() - started
        return _Detected(None if self._two_pass else frame, proxy, found, frame.pts)

    def _compensate(self, frame: Frame, pose: Transform, wanted: np.ndarray) -> Frame:
        return self._warp(frame, pose @ self.analysis.kind.from_vector(wanted).inverse)

    def _warp(self, frame: Frame, warp: Transform) -> Frame:
        compensator = self.stages["compensator"]
        picture = self._call("compensator", compensator.compensate, frame.index, frame.picture,
                             warp)
        _check_picture(compensator, frame, picture)
        if self.side_by_side:
            picture = _beside(frame.picture, picture)
        return Frame(frame.index, frame.pts, frame.time_base, picture)

    def _call(self, kind: str, method, index: int, *args):
        return call_stage(self.stages[kind], f"frame {index}", method, *args)


def _build(kind: str, stage_config) -> Stage:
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


def _yield_to_the_encoder() -> None:
    """Lower the calling thread's priority (Linux: setpriority on a thread id nices that thread
    alone). Detection runs queues ahead of the encoder, so it can wait: while the encoder keeps
    every core busy, it works in the encoder's idle moments instead of taking turns with it."""
    if sys.platform.startswith("linux"):
        thread = threading.get_native_id()
        try:
            os.setpriority(os.PRIO_PROCESS, thread, os.getpriority(os.PRIO_PROCESS, thread) + 10)
        except OSError:
            pass  # not permitted: run at the usual priority


class _LibraryThreads:
    """The process-wide thread settings of OpenCV and BLAS, held at one thread while any run
    is going: the first run to start saves and sets them, the last to end restores them, so
    runs on several threads at once (the Python API, a batch on threads) never restore each
    other's settings in the middle."""

    def __init__(self):
        self._lock = threading.Lock()
        self._runs = 0
        self._saved = None

    @contextmanager
    def single(self):
        with self._lock:
            if self._runs == 0:
                limits = threadpool_limits(limits=1, user_api="blas")
                self._saved = (cv2.getNumThreads(), limits)
                cv2.setNumThreads(1)
            self._runs += 1
        try:
            yield
        finally:
            with self._lock:
                self._runs -= 1
                if self._runs == 0:
                    threads, limits = self._saved
                    cv2.setNumThreads(threads)
                    limits.restore_original_limits()
                    self._saved = None


_LIBRARY_THREADS = _LibraryThreads()


def _one_thread_per_library_call():
    """Run with BLAS and OpenCV single-threaded. The run already keeps a thread per step busy
    and the encoder takes every core; stages multiply small matrices and detect on small
    proxies, where extra workers only wake and spin on the encoder's cores (BLAS: 6.7 CPU-s
    over a 164-frame 1080p clip; OpenCV: SIFT on the 240 px proxy takes 20% more CPU on two
    threads than on one, k-means 2.7 times as much, and the 1080p warp gains no CPU time)."""
    return _LIBRARY_THREADS.single()


def _temporary_path(target: Path) -> Path:
    """A hidden file beside the target, ending like it so the muxer is chosen the same way."""
    return temporary_path(target)


class _Poses:
    """A growing (N, C) array of poses, stored flat: memory grows by C floats a frame."""

    def __init__(self, components: int):
        self.components = components
        self.values = array("d")

    def append(self, pose) -> None:
        self.values.extend(np.asarray(pose, dtype=np.float64).reshape(self.components))

    def extend(self, poses) -> None:
        for pose in poses:
            self.append(pose)

    def __len__(self) -> int:
        return len(self.values) // self.components

    def __getitem__(self, index: int) -> np.ndarray:
        start = index * self.components
        return np.array(self.values[start: start + self.components])

    def array(self) -> np.ndarray:
        """The poses as an (N, C) array over the same memory (no copy: the run is over)."""
        return np.frombuffer(self.values, dtype=np.float64).reshape(-1, self.components)


class _Framing:
    """Running figures of the compensator's per-frame ``crop`` and ``border`` (StageData),
    for the summary: constant memory whatever the length."""

    def __init__(self):
        self.stats = {key: [0, 0.0, np.inf, -np.inf] for key in ("crop", "border")}

    def collect(self, message: messages.StageData) -> None:
        if message.source != "compensator":
            return
        for key, stats in self.stats.items():
            if key in message.data:
                value = float(message.data[key])
                stats[0] += 1
                stats[1] += value
                stats[2], stats[3] = min(stats[2], value), max(stats[3], value)

    def summary(self) -> tuple[dict | None, dict | None]:
        (crops, crop_sum, crop_min, crop_max), (borders, border_sum, _, border_max) = \
            self.stats.values()
        crop = {"min": crop_min, "mean": crop_sum / crops, "max": crop_max} if crops else None
        border = {"mean": border_sum / borders, "max": border_max} if borders else None
        return crop, border


class _Progress:
    """A phase's frames: each one done is a progress message on the bus and the point where a
    requested stop ends the run (between frames, where the run's cleanup can take over)."""

    def __init__(self, bus: messages.Bus, total: int | None, phase: str,
                 stop: threading.Event | None):
        self.bus, self.total, self.phase, self.stop = bus, total, phase, stop
        self.count = 0
        self.started = time.perf_counter()

    def step(self) -> None:
        check_stop(self.stop)
        self.count += 1
        elapsed = time.perf_counter() - self.started
        self.bus.post(messages.Progress("runner", self.count, self.total,
                                        self.count / elapsed if elapsed else 0.0, self.phase))


class _Queue:
    """A queue between two threads bounded in items and in bytes of decoded pictures
    (:func:`held_bytes`): ``put`` waits while it holds ``items`` entries or while the new one
    would take it past ``limit`` bytes; an empty queue takes any one item, however large."""

    def __init__(self, items: int, limit: int):
        self.items, self.limit = items, limit
        self.bytes = 0
        self._entries: deque = deque()
        self._changed = threading.Condition()

    def put(self, item, timeout: float | None = None) -> None:
        """Queue ``item``, waiting for room at most ``timeout`` seconds (then queue.Full)."""
        size = held_bytes(item)
        with self._changed:
            if not self._changed.wait_for(lambda: self._room(size), timeout):
                raise queue.Full
            self._entries.append((item, size))
            self.bytes += size
            self._changed.notify_all()

    def _room(self, size: int) -> bool:
        return not self._entries or (len(self._entries) < self.items and
                                     self.bytes + size <= self.limit)

    def get(self):
        with self._changed:
            self._changed.wait_for(lambda: self._entries)
            item, size = self._entries.popleft()
            self.bytes -= size
            self._changed.notify_all()
            return item


class _Pump:
    """Iterates ``items`` on a thread of its own, a bounded queue ahead of the consumer;
    ``prepare``, if given, turns each :class:`Frame` into what is queued (other items pass).
    Neither thread keeps an item once it has passed it on."""

    def __init__(self, items, channel: _Queue, name: str, prepare=None, yielding: bool = False,
                 workers: int = 1):
        self.queue = channel
        self.yielding = yielding
        self.workers = workers  # frames prepared at once, on threads of their own, in order
        self.stop = threading.Event()
        self.error: BaseException | None = None
        self.prepare = prepare
        self.thread = threading.Thread(target=self._work, args=(items,), daemon=True,
                                       name=f"stabflow-{name}")
        self.thread.start()

    def _work(self, items) -> None:
        if self.yielding:
            _yield_to_the_encoder()
        iterator = iter(items)
        pool = ThreadPoolExecutor(self.workers, f"{self.thread.name}-") if self.workers > 1 \
            else None
        ahead: deque[Future] = deque()  # with workers: prepared or being prepared, in order
        try:
            for item in iterator:
                if self.prepare is not None and isinstance(item, Frame):
                    if pool is None:
                        item = self.prepare(item)
                    else:
                        ahead.append(pool.submit(self.prepare, item))
                        item = None
                        if len(ahead) < self.workers:
                            continue
                        item = ahead.popleft().result()  # the oldest frame, prepared
                elif ahead:  # another stream's item: the frames read before it go first
                    while ahead:
                        if not self._offer(ahead.popleft().result()):
                            return
                if not self._offer(item):
                    return
                item = None  # not kept while the next one is read
            while ahead:
                if not self._offer(ahead.popleft().result()):
                    return
        except BaseException as error:  # handed to the consumer thread
            self.error = error
        finally:
            if pool is not None:
                pool.shutdown(wait=True, cancel_futures=True)
            if hasattr(iterator, "close"):
                iterator.close()  # stops an upstream pump too
        self._offer(_END)

    def _offer(self, item) -> bool:
        """Queue ``item`` unless the consumer has stopped listening; say whether it was queued."""
        while not self.stop.is_set():
            try:
                self.queue.put(item, timeout=0.1)
                return True
            except queue.Full:
                continue
        return False

    def __iter__(self):
        try:
            while True:
                item = self.queue.get()
                if item is _END:
                    break
                yield item
                item = None  # not kept while waiting for the next one
            if self.error is not None:
                raise self.error
        finally:
            self.stop.set()
            self.thread.join()


class _Peeked:
    """A reader whose items up to the first frame are read ahead, to learn that frame's size
    before the run takes its shape; iterating gives them again, then the rest."""

    def __init__(self, reader):
        self.streams = reader.streams
        self._items = iter(reader)
        self._head = []
        for item in self._items:
            self._head.append(item)
            if isinstance(item, Frame):
                break
        first = next((item for item in self._head if isinstance(item, Frame)), None)
        self.frame_bytes = picture_bytes(first.picture) if first is not None else 0

    def __iter__(self):
        head, self._head = self._head, []
        try:
            yield from head
            del head
            yield from self._items
        finally:
            if hasattr(self._items, "close"):
                self._items.close()


class _Encoder:
    """Feeds the sink on a thread of its own behind a bounded queue."""

    def __init__(self, run: _Run, reader, temporary: Path):
        sink = run.stages["sink"]
        streams = reader.streams
        if run.side_by_side:  # the sink learns the wider picture it will be given
            streams = dataclasses.replace(streams, video=dataclasses.replace(
                streams.video, width=2 * streams.video.width))
        self.writer = call_stage(sink, f"opening {run.target}", sink.open, temporary, streams)
        self.run = run
        self.queue = run._queue()
        self.error: BaseException | None = None
        self.abort = threading.Event()  # a failed run: drop what is queued, encode nothing more
        self.thread = threading.Thread(target=self._work, daemon=True, name="stabflow-encode")
        self.thread.start()

    def put(self, item) -> None:
        while True:
            if self.error is not None:
                raise self.error
            try:
                self.queue.put(item, timeout=0.1)
                return
            except queue.Full:
                continue

    def _work(self) -> None:
        try:
            while (item := self.queue.get()) is not _END:
                if self.abort.is_set():
                    continue
                if isinstance(item, Frame):
                    self.writer.write(item)
                else:
                    self.writer.passthrough(item)
                item = None  # not kept while waiting for the next one
        except BaseException as error:
            self.error = _as_sink_error(self.run, error)
            while self.queue.get() is not _END:
                pass

    def __enter__(self):
        return self

    def __exit__(self, kind, value, traceback):
        if kind is not None:
            self.abort.set()
        self.queue.put(_END)
        self.thread.join()
        complete = kind is None and self.error is None
        try:
            self.writer.close(complete)
        except Exception as error:
            if complete:
                raise _as_sink_error(self.run, error) from error
        if kind is None and self.error is not None:
            raise self.error
        return False


def _as_sink_error(run: _Run, error: BaseException) -> BaseException:
    if isinstance(error, (StabflowError, KeyboardInterrupt, Stopped)):
        return error
    return MediaError(f"{run.stages['sink']} failed writing {run.target}: "
                      f"{type(error).__name__}: {error}")
