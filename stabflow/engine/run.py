"""One run of a pipeline on one input: decode -> analyse -> smooth -> compensate -> encode.

Decode and encode run in their own threads behind bounded queues (:mod:`~stabflow.engine.pump`,
:mod:`~stabflow.engine.encoder`), so both cores work and memory is bounded by the queues and
the smoother's lookahead, never by the video's length. A third thread makes each frame's proxy
and runs the feature backend's frame-local ``detect`` (on ``analysis.threads`` threads at once,
one per core by default, for a backend whose ``detect`` may run concurrently), so that work
overlaps decoding and the sequential analysis of the frames before it; beside an encoder (a
single pass) it runs at a lower priority, so that it takes the encoder's idle moments rather
than its cores.

A run takes one of two shapes, decided once the stages have started and the first frame is
decoded: a single pass (:class:`~stabflow.engine.chain.Stabilizer`: each frame encoded the
smoother's lookahead after it was decoded), or two passes when the smoother (``lookahead`` None)
or the compensator (framing over the whole clip) needs the whole camera path, or when the
lookahead would hold more frames than :class:`~stabflow.engine.budget.FrameBudget` allows: the
first pass analyses the clip keeping only the path (a few floats a frame) and queues only the
proxies, the second decodes it again and renders.
"""

from __future__ import annotations

import importlib
import threading
import time

import numpy as np

from .. import bus as messages
from ..config import PipelineConfig
from ..errors import MediaError, PluginError, StageError, UsageError, check_stop
from ..files import discard, publish, temporary_path
from ..locations import FILE, Location
from ..geometry import Transform
from ..motion import Motion
from ..records import PipelineInfo, RunSummary
from ..media import Frame, Picture
from ..stage import Stage, call_stage
from .budget import FrameBudget, picture_bytes
from .chain import CameraPath, Chain, Renderer, Stabilizer
from .encoder import Encoder
from .progress import Framing, Progress
from .pump import Detected, Peeked, Pump, Queue
from .threads import cores, one_thread_per_library_call

#: Seconds of frames a live input that does not wait (a camera, UDP) may queue ahead of the
#: analysis, within the budget's bytes, before frames are dropped: a burst passes (what the
#: demuxer read while probing the stream, a moment's stall), a lasting lag does not.
BURST = 2.0


class Run:
    """A run of ``config`` on ``input_file`` into ``output_file`` (None: the sink hands the
    frames on, as :meth:`stabflow.Pipeline.frames`' does). ``motion``: render from a measured
    motion instead of analysing; ``sink`` replaces the pipeline's; ``stop``: once set, the run
    ends at its next frame."""

    def __init__(self, config: PipelineConfig, input_file: Location,
                 output_file: Location | None,
                 bus: messages.Bus, motion: Motion | None = None, sink: Stage | None = None,
                 side_by_side: bool = False, stop: threading.Event | None = None):
        self.config = config
        # A live input (read once, as it comes) is recorded until it ends or ``stop`` is set:
        # a stop ends the input there and the output is finished with what came; a file's run
        # stops at its next frame and leaves nothing.
        self.live = not input_file.rereadable
        self.ends_input, self.stop = (stop, None) if self.live else (None, stop)
        self.dropped = 0  # live: frames dropped as they came while the run was behind
        # live: when each frame in flight came out of the source (by pts), and the waits from
        # there to the encoder of those written: count, sum, longest (seconds)
        self._arrivals: dict[int, float] = {}
        self._waits = [0, 0.0, 0.0]
        self.motion = motion
        self.input_file, self.output_file = input_file, output_file
        self.bus = bus
        self.chain = Chain.from_pipeline(config, bus, sink, side_by_side=side_by_side)
        self.stages = self.chain.stages
        self.analysis = self.chain.analysis
        self.warnings: list[str] = []
        self._framing = Framing()
        self.budget = FrameBudget.from_analysis(config.analysis)
        self._started = False
        self._two_pass = False  # decided once the stages have started and a frame is decoded
        self._window: int | None = None  # frames held on each side for the fill: likewise
        self._detect_seconds = 0.0  # spent in _detect, on the detect thread(s)
        self._detect_lock = threading.Lock()

    # -- the two shapes of a run ------------------------------------------------------------

    def execute(self) -> RunSummary:
        collect = lambda message: self.warnings.append(message.text)  # noqa: E731
        self.bus.subscribe(collect, messages.Warning)
        self.bus.subscribe(self._framing.collect, messages.StageData)
        try:
            with one_thread_per_library_call():
                return self._execute()
        finally:
            self.bus.unsubscribe(collect)
            self.bus.unsubscribe(self._framing.collect)

    def _execute(self) -> RunSummary:
        started = time.perf_counter()
        # A file is written to a temporary file beside it, renamed when complete; standard
        # output, a pipe or a URL is written as the frames come.
        output = self.output_file
        temporary = None
        if output is not None:
            temporary = Location.of(temporary_path(output.path)) if output.kind == FILE \
                else output
        try:
            info, camera, frames, analysis_seconds = self._first_pass(temporary)
            if info.two_pass:
                frames = self._render(temporary, camera)
            check_stop(self.stop)  # asked to stop after the last frame: still nothing written
            if temporary is not None and temporary.kind == FILE:
                publish(temporary.path, output.path)
        except BaseException as error:
            if temporary is not None and temporary.kind == FILE:
                discard(temporary.path)
            if isinstance(error, Exception):
                self.bus.post(messages.Error("runner", str(error)))
            raise
        seconds = time.perf_counter() - started
        self.bus.post(messages.EndOfStream("runner", frames))
        path = camera.measured.array()
        summary = RunSummary(str(self.input_file), str(self.output_file), frames, seconds,
                             frames / seconds if seconds else 0.0,
                             len(path) / analysis_seconds if analysis_seconds else 0.0,
                             self.analysis.weak, self.analysis.cuts, list(self.warnings),
                             *self._framing.summary(), self.chain.kind.components,
                             info.latency, self._milliseconds(info.latency),
                             self._measured_latency(), self.dropped, path,
                             camera.desired.array())
        self._hook("stabflow_finish_pipeline", info=info, summary=summary)
        return summary

    def _hook(self, name: str, **arguments) -> None:
        """Call a hook of the run: a plugin failing there is a run-time error (exit 1), since
        media is open by then (and at the finish, the output is already in place)."""
        try:
            self.config.plugins.call(name, **arguments)
        except PluginError as error:
            written = f" ({self.output_file} was written)" \
                if name == "stabflow_finish_pipeline" and self.output_file is not None else ""
            raise StageError(f"{error}{written}") from error

    def _milliseconds(self, frames: int | None) -> float | None:
        """``frames`` of the input's video, in milliseconds (None without a frame rate)."""
        video = self.chain.caps.video if self.chain.caps is not None else None
        if frames is None or video is None or not video.fps:
            return None
        return round(1000.0 * frames / float(video.fps), 1)

    def _ahead(self) -> int:
        """Frames a frame waits for after its desired pose is known: the fill's window, or a
        live stream's compensator planning further ahead."""
        compensator = self.stages["compensator"].lookahead or 0
        return max(self._window or 0, compensator)

    def _info(self, two_pass: bool) -> PipelineInfo:
        latency = None if two_pass else self.stages["smoother"].lookahead + self._ahead()
        return PipelineInfo(self.input_file, self.output_file,
                            {kind: stage.name for kind, stage in self.stages.items()},
                            two_pass, latency)

    def _first_pass(self, temporary: Location | None):
        """Analyse the clip (and render it, in a single-pass run): the pipeline's info, the
        camera path, the frames written (None when a render pass is to follow) and the analysis
        time. The reader is gone when this returns: PyAV frees a decoder (its threads'
        pictures, some 30 MiB at 1080p) only with the last reference to it, which must not last
        into the second pass."""
        if self.motion is not None:
            return self._from_motion()
        # What the stages import at first use (filterpy's Kalman filter, some 0.7 CPU-s) is
        # imported on a thread while the input opens and the first frames are decoded and
        # detected; a live input waits for it, so that the frames coming do not.
        self._imports = Imports([module for stage in self.stages.values()
                                 for module in stage.lazy_imports])
        if self.live:
            self._imports.wait()
        with self._open_source() as reader:
            items = Peeked(reader)
            self._two_pass = self._needs_two_passes(items.picture)
            self._fit_window(items.picture)
            info = self._info(self._two_pass)
            self._hook("stabflow_start_pipeline", info=info)
            if self.live:
                late = self._milliseconds(info.latency)
                self.bus.post(messages.Note("runner", f"{self.input_file}: live, one pass: each "
                                            f"frame is encoded {info.latency} frames"
                                            f"{f' ({late:g} ms)' if late is not None else ''} "
                                            "after it arrives"))
            if self._two_pass:
                camera, analysis_seconds = self._analyse_only(items)
                return info, camera, None, analysis_seconds
            return (info, *self._single_pass(items, temporary))

    def _needs_two_passes(self, picture: Picture | None) -> bool:
        """Whether the whole path must be known before the first frame is rendered, or the
        smoother's lookahead and the fill's window would hold more frames like ``picture``
        (the first) than the budget allows (read after the stages have started: a stage may
        decide from the stream's caps)."""
        smoother, compensator = self.stages["smoother"], self.stages["compensator"]
        lookahead = smoother.lookahead
        whole = [stage for stage in (smoother, compensator) if stage.lookahead is None]
        if whole and not self.input_file.rereadable:
            raise UsageError(f"{self.input_file}: is read once, as it comes, but {whole[0]} "
                             "needs the whole clip before the first frame is rendered; run the "
                             "'live' preset, or a pipeline of one pass (a smoother with a "
                             "window, a compensator with framing: window or none)")
        if whole:
            return True
        compensator_ahead = compensator.lookahead or 0
        held = lookahead * _bytes(picture) + \
            self._window_bytes(max(self._wanted_window(), compensator_ahead), picture)
        if self.budget.holds(held):
            return False
        if not self.input_file.rereadable:
            ahead = max(self._wanted_window(), compensator_ahead)
            raise UsageError(f"{self.input_file}: is read once, as it comes, in one pass, which "
                             f"holds {lookahead + ahead} of its frames (the smoother's lookahead "
                             f"{lookahead}, the framing's and fill's {ahead}): more than "
                             f"analysis.memory ({self.config.analysis['memory']:g} MiB) "
                             "allows; raise it, or run the 'live' preset")
        return True

    def _wanted_window(self) -> int:
        fill = self.stages.get("fill")
        return fill.window if fill is not None else 0

    def _window_bytes(self, window: int, picture: Picture | None) -> int:
        """The bytes the renderer holds for a fill's ``window`` of frames like ``picture``: the
        frames not rendered yet, and what the fill keeps of the window's (:meth:`Fill.hold`:
        the frames themselves, or reduced copies besides them)."""
        frame = _bytes(picture)
        fill = self.stages.get("fill")
        if not window or fill is None or picture is None:
            return frame
        kept = call_stage(fill, "hold", fill.hold, picture)
        if kept is picture:
            return (2 * window + 1) * frame
        return (window + 1) * frame + (2 * window + 1) * picture_bytes(kept)

    def _fit_window(self, picture: Picture | None) -> None:
        """The frames held on each side of the one rendered for the fill's window: all it asks
        for, unless (in a second pass, alone in the lookahead's share of the budget) they
        would hold more than the budget allows, with a warning."""
        wanted = self._window = self._wanted_window()
        if not self._two_pass:
            return
        while self._window and not self.budget.holds(self._window_bytes(self._window, picture)):
            self._window -= 1
        if self._window < wanted:
            text = (f"stages.fill: holds {self._window} frames on each side, not the {wanted} "
                    f"its window asks for: analysis.memory "
                    f"({self.config.analysis['memory']:g} MiB) holds no more of these frames; "
                    "raise it for the whole window")
            self.bus.post(messages.Warning("runner", text))

    def _analysed(self, reader, observe: bool = True):
        """Each of the reader's items with its analysis step (None for another stream's item):
        the one loop of every pass that analyses. Adds the time spent to ``_step_seconds``."""
        for item in self._detected(reader):
            if not isinstance(item, Detected):
                yield item, None
                continue
            tick = time.perf_counter()
            step = self.chain.step(item.proxy, item.features, observe=observe)
            self._step_seconds += time.perf_counter() - tick
            yield item, step

    def _single_pass(self, reader: Peeked, temporary: Location | None):
        """Analyse and render as the frames come; the first pose waits for the imports (a
        frame waiting for its desired pose is held, so poses are not put off)."""
        stabilizer = Stabilizer(self.chain, self._window)
        self._step_seconds = 0.0
        with self._encoder(reader, temporary) as encoder:
            if self.live:  # a rate and a latency, no end to count down to
                late = self.stages["smoother"].lookahead + self._ahead()
                progress = Progress(self.bus, None, "live", None, self._milliseconds(late))
            else:
                progress = Progress(self.bus, reader.streams.video.frames, "render", self.stop)

            def encode(frames) -> None:
                for frame in frames:
                    encoder.put(frame)
                    self._waited(frame)
                    progress.step()

            for item, step in self._analysed(reader):
                if step is None:
                    encoder.put(item)
                    continue
                self._imports.wait()
                encode(stabilizer.push(item.frame, step))
            encode(stabilizer.finish())
        return (stabilizer.camera, len(stabilizer.camera.desired),
                self._step_seconds + self._detect_seconds)

    def _analyse_only(self, reader: Peeked) -> tuple[CameraPath, float]:
        """The first pass of a two-pass run: the camera path and the desired one, no output.
        The poses wait for the smoother until the imports are done (nothing is rendered before
        the second pass), so the analysis goes on meanwhile."""
        started = time.perf_counter()
        self._step_seconds = 0.0
        camera = self.chain.camera()
        progress = Progress(self.bus, reader.streams.video.frames, "analyse", self.stop)
        waiting: list[tuple[np.ndarray, bool]] = []

        def smooth() -> None:
            for pose, reliable in waiting:
                camera.push(pose, reliable)
            waiting.clear()

        for item, step in self._analysed(reader):
            if step is not None:  # other streams' packets are copied in the second pass
                waiting.append((step.pose.vector, step.reliable))
                if self._imports.done:
                    smooth()
                progress.step()
        self._imports.wait()
        smooth()
        camera.finish()
        return camera, time.perf_counter() - started

    def _from_motion(self):
        """The first pass when rendering from a measured motion: the stream is checked against
        it, its path goes through the smoother; no frame is analysed (two passes, always)."""
        motion = self.motion
        with self._open_source() as reader:
            video = reader.streams.video
            if (video.width, video.height) != (motion.width, motion.height):
                raise MediaError(f"{self.input_file}: is {video.width}x{video.height}, the "
                                 f"motion was measured on {motion.width}x{motion.height}")
        if motion.kind is not self.chain.kind:
            raise UsageError(f"the motion is {motion.kind.kind}, the pipeline's motion model "
                             f"measures {self.chain.kind.kind}: its smoother and "
                             f"compensator expect that kind")
        self._two_pass = True
        info = self._info(True)
        self._hook("stabflow_start_pipeline", info=info)
        camera = self.chain.camera()
        for pose, reliable in zip(motion.path(), motion.reliable()):
            camera.push(pose, reliable)
        camera.finish()
        return info, camera, None, 0.0

    def measure(self) -> Motion:
        """Analyse the clip only: its motion, frame by frame, keyed by pts."""
        with self._open_source() as reader:
            video = reader.streams.video
            measured = Motion(self.chain.kind, video.width, video.height, video.fps,
                              video.time_base, settings=self.config.settings_digest())
            self._two_pass = True  # only the proxies are kept
            self._step_seconds = 0.0
            progress = Progress(self.bus, video.frames, "analyse", self.stop)
            for item, step in self._analysed(reader, observe=False):
                if step is None:
                    continue
                estimate = step.estimate
                if estimate is None:
                    measured.append(item.pts, Transform(), "ok", len(step.matches), 0)
                else:
                    measured.append(item.pts, estimate.transform, estimate.status,
                                    len(step.matches), estimate.n_used)
                progress.step()
        return measured

    def _render(self, temporary: Location | None, camera: CameraPath) -> int:
        """The second pass: every frame decoded again, warped by its planned warp, encoded."""
        frames = len(camera.measured)
        written = 0
        renderer = None
        # The analysis pass already reported what the source found; decode quietly this time.
        with self._open_source(quiet=True) as reader:
            with self._encoder(reader, temporary) as encoder:
                progress = Progress(self.bus, frames, "render", self.stop)

                def encode(rendered: list[Frame]) -> None:
                    nonlocal written
                    for frame in rendered:
                        encoder.put(frame)
                        written += 1
                        progress.step()

                for item in Pump(reader, self._queue(), "decode"):
                    if not isinstance(item, Frame):
                        encoder.put(item)
                        continue
                    if renderer is None:
                        if self._window is None:  # rendering from a motion: known only now
                            self._fit_window(item.picture)
                        renderer = Renderer(self.chain, camera, self._window)
                    if item.index >= frames:
                        raise MediaError(f"{self.input_file}: decoded more frames the second "
                                         f"time ({item.index + 1}) than the first ({frames})"
                                         if self.motion is None else
                                         f"{self.input_file}: has more frames than the motion "
                                         f"({frames})")
                    if self.motion is not None:
                        self._check_pts(item)
                    encode(renderer.push(item))
                    item = None  # not kept while the next frame decodes (unless held)
                if renderer is not None:
                    encode(renderer.finish())
        if written != frames:
            raise MediaError(f"{self.input_file}: decoded {written} frames the second time, "
                             f"{frames} the first" if self.motion is None else
                             f"{self.input_file}: has {written} frames, the motion {frames}")
        return written

    def _check_pts(self, frame: Frame) -> None:
        """Rendering from a motion: each frame is the one the motion was measured on."""
        expected = self.motion.pts[frame.index]
        if expected is not None and frame.pts != expected:
            raise MediaError(f"{self.input_file}: frame {frame.index} has pts {frame.pts}, the "
                             f"motion's has {expected}: it was measured on another video")

    def _open_source(self, quiet: bool = False):
        source = self.stages["source"]
        source.bus = None if quiet else self.bus
        reader = call_stage(source, f"opening {self.input_file}", source.open, self.input_file)
        if not self._started:  # the stages learn the stream once, before its first frame
            self._started = True
            self.chain.start(reader.streams.video, live=self.live)
        return reader

    def _encoder(self, reader, temporary: Location | None) -> Encoder:
        return Encoder(self.stages["sink"], reader.streams, temporary, self.output_file,
                       self._queue(), wide=self.chain.side_by_side)

    # -- per-frame work ----------------------------------------------------------------------

    def _queue(self) -> Queue:
        """A queue between two of the run's threads: ``analysis.queue`` items, the budget's
        share of bytes."""
        return Queue(self.config.analysis["queue"], self.budget.queue)

    def _detected(self, reader) -> Pump:
        """The reader's items, each frame as :class:`Detected`: decoding and detection run on
        threads of their own, each a queue ahead of the next."""
        workers = 1
        if self.stages["features"].concurrent_detect:
            workers = self.config.analysis["threads"] or cores()
        if self.live:
            channel = self._queue()
            if self.input_file.realtime:  # a burst (the demuxer's probe, a stall) is not a lag
                fps = reader.streams.video.fps
                channel.items = max(channel.items, round(BURST * float(fps or 30)))
            decoded = Pump(self._arrived(_until(reader, self.ends_input)), channel, "decode",
                           behind=self._behind if self.input_file.realtime else None)
        else:
            decoded = Pump(reader, self._queue(), "decode")
        # Detection yields to the encoder where one runs beside it (a single pass); in a first
        # pass nothing else needs the cores, and a lowered priority would leave the detect
        # threads one core between them beside the analysis thread (measured: the analysis
        # of park_walk 30 % slower).
        return Pump(decoded, self._queue(), "detect", self._detect, yielding=not self._two_pass,
                    workers=workers)

    def _arrived(self, items):
        """``items``, each frame's arrival noted (a live input: for the latency measured)."""
        for item in items:
            if isinstance(item, Frame) and item.pts is not None:
                self._arrivals[item.pts] = time.perf_counter()
            yield item

    def _waited(self, frame: Frame) -> None:
        """A live input's frame handed to the encoder: how long since it arrived."""
        arrived = self._arrivals.pop(frame.pts, None) if self.live else None
        if arrived is not None:
            wait = time.perf_counter() - arrived
            count, total, longest = self._waits
            self._waits = [count + 1, total + wait, max(longest, wait)]

    def _measured_latency(self) -> dict | None:
        """The waits from arrival to the encoder, ms: mean and longest (live inputs)."""
        count, total, longest = self._waits
        if not count:
            return None
        return {"mean": round(1000.0 * total / count, 1), "max": round(1000.0 * longest, 1)}

    def _behind(self, frame: Frame) -> None:
        """A live input's frame that came while the queue ahead of the analysis was full
        (:data:`BURST` seconds of frames, or the budget's bytes): dropped (the input is never
        kept waiting), counted, said once."""
        self.dropped += 1
        self._arrivals.pop(frame.pts, None)
        if self.dropped == 1:
            self.bus.post(messages.Warning("runner", f"{self.input_file}: frames come faster "
                                           f"than they are stabilised; dropping those that "
                                           f"find the queue full (from frame {frame.index})",
                                           frame.index))

    def _detect(self, frame: Frame) -> Detected:
        """The frame-local part of the analysis; the detect thread runs it ahead of the step.
        The first pass of a two-pass run lets the frame go here (it renders in the second)."""
        started = time.perf_counter()
        proxy = self.chain.proxy(frame)
        found = self.analysis.detect(proxy)
        with self._detect_lock:
            self._detect_seconds += time.perf_counter() - started
        return Detected(None if self._two_pass else frame, proxy, found, frame.pts)


class Imports:
    """``modules`` imported on a thread of their own, started at once. A module that fails to
    import is left to fail again where a stage imports it, naming the stage."""

    def __init__(self, modules: list[str]):
        self._thread = threading.Thread(target=self._import, args=(dict.fromkeys(modules),),
                                        daemon=True, name="stabflow-imports")
        self._thread.start()

    @staticmethod
    def _import(modules) -> None:
        for module in modules:
            try:
                importlib.import_module(module)
            except Exception:  # noqa: BLE001 - reported by the stage that needs it
                return

    @property
    def done(self) -> bool:
        return not self._thread.is_alive()

    def wait(self) -> None:
        self._thread.join()


def _until(items, stop: threading.Event | None):
    """``items`` until ``stop`` is set (checked after each): a live input's end on request."""
    for item in items:
        yield item
        if stop is not None and stop.is_set():
            return


def _bytes(picture: Picture | None) -> int:
    return picture_bytes(picture) if picture is not None else 0
