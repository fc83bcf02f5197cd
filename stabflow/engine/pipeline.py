"""The public entry point: :class:`Pipeline`, a validated pipeline ready to run on any number of
inputs (``run``, ``frames``, ``analyze``, ``render``). Everything that would lose data or cannot
work is refused here, before any media is opened."""

from __future__ import annotations

import queue
import threading

from .. import bus as messages
from ..config import PipelineConfig, build_config, load_pipeline
from ..errors import Stopped, UsageError
from ..motion import Motion
from ..records import RunSummary
from ..files import check_name
from ..locations import FILE, Location, check_readable
from ..media import Frame, VideoStream
from ..stage import Sink, Stage, call_stage
from .pump import END, put_until
from .run import Run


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
        raises :class:`~stabflow.errors.Stopped`; on a live input (not a regular file, or a
        :class:`~stabflow.Location` read ``live``) it ends the input there instead, and the
        run finishes with what came. ``input`` and ``output``: a path, ``-`` (standard input
        or output), a URL, an open binary stream or a :class:`~stabflow.Location`."""
        config = self.config.with_overrides(overrides) if overrides else self.config
        input = input if input is not None else config.input
        output = output if output is not None else config.output
        if input is None:
            raise UsageError("no input: give -i/--input or 'input:' in the pipeline")
        if output is None:
            raise UsageError("no output: give -o/--output or 'output:' in the pipeline")
        source, target = Location.of(input), Location.of(output)
        check_paths(source, target, overwrite)
        check_output(config, target)
        return Run(config, source, target, bus or messages.Bus(),
                   side_by_side=side_by_side, stop=stop).execute()

    def frames(self, input, *, bus: messages.Bus | None = None):
        """The stabilized frames of ``input``, in order, as :class:`~stabflow.Frame` s (index,
        pts, time base and the picture, as the sink would encode it; ``frame.to_ndarray()``):
        for embedding stabflow in other tools; no file is written. Leaving the loop early stops
        the run. ``input`` as for :meth:`run`."""
        source = Location.of(input)
        check_readable(source)
        handoff: queue.Queue = queue.Queue(maxsize=2)
        sink = _HandoffSink(handoff)
        failure: list[BaseException] = []

        def work():
            try:
                Run(self.config, source, None, bus or messages.Bus(), sink=sink).execute()
            except BaseException as error:  # handed to the consumer
                failure.append(error)
            finally:
                put_until(handoff, END, sink.stopped.is_set)

        thread = threading.Thread(target=work, daemon=True, name="stabflow-frames")
        thread.start()
        try:
            while (frame := handoff.get()) is not END:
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
        source = Location.of(input)
        check_readable(source)
        if output is not None:
            check_target(source, Location.of(output), overwrite)
        motion = Run(self.config, source, None, bus or messages.Bus(), stop=stop).measure()
        if output is not None:
            motion.write(output)
        return motion

    def render(self, input, motion, output, *, overwrite: bool = False,
               bus: messages.Bus | None = None, stop: threading.Event | None = None,
               **overrides) -> RunSummary:
        """Stabilize ``input`` into ``output`` from a measured ``motion`` (a
        :class:`~stabflow.motion.Motion` or a motion file) with this pipeline's smoother and
        compensator: the analysis is not run again. ``stop`` as for :meth:`run`."""
        from .. import motion as motions

        config = self.config.with_overrides(overrides) if overrides else self.config
        source, target = Location.of(input), Location.of(output)
        check_paths(source, target, overwrite)
        check_output(config, target)
        if not isinstance(motion, Motion):
            video = Pipeline(config).probe(source)
            motion = motions.read(motion, (video.width, video.height))
        return Run(config, source, target, bus or messages.Bus(), motion, stop=stop).execute()

    def probe(self, input) -> VideoStream:
        """What the pipeline's source stage says of ``input``'s video (size, rate, pixel
        format, ...) before any frame: what :meth:`Chain.start` tells the stages."""
        source = Location.of(input)
        check_readable(source)
        stage = self.build("source")
        with call_stage(stage, f"opening {source}", stage.open, source, True) as reader:
            return reader.streams.video


def check_target(source: Location, target: Location, overwrite: bool) -> None:
    """An output file that would replace the input or an existing file (without
    ``overwrite``), or that has nowhere to go, is refused before anything is opened (a usage
    error: exit 2). Standard output, a pipe, a URL or a stream is written as it is."""
    if target.kind != FILE:
        return
    target = target.path
    check_name(target)
    if target.exists() and source.kind == FILE and target.resolve() == source.path.resolve():
        raise UsageError(f"{target}: output is the input; choose another output path")
    if target.is_dir():
        raise UsageError(f"{target}: output is a directory; give a file name")
    if target.exists() and not overwrite:
        raise UsageError(f"{target}: already exists (use --overwrite to replace it)")
    if not target.parent.exists():
        raise UsageError(f"{target.parent}: output directory does not exist")


def check_paths(source: Location, target: Location, overwrite: bool) -> None:
    """Refuse, before anything is opened, every input/output combination that would lose data."""
    check_readable(source)
    check_target(source, target, overwrite)


def check_output(config: PipelineConfig, target: Location) -> None:
    """The sink refuses, before any media is opened, an output it cannot write as named
    (:meth:`~stabflow.stage.Sink.check_output`)."""
    sink = config.stages["sink"].build()
    call_stage(sink, f"checking {target}", sink.check_output, target)


class _HandoffSink(Sink):
    """The sink of :meth:`Pipeline.frames`: each encoded-to-be frame goes to the consumer."""

    name, description = "frames", "frames handed to Pipeline.frames' consumer"

    def __init__(self, handoff: queue.Queue):
        super().__init__()
        self.handoff = handoff
        self.stopped = threading.Event()

    def open(self, location, streams):
        return self

    def write(self, frame: Frame) -> None:
        if not put_until(self.handoff, frame, self.stopped.is_set):
            raise Stopped("the consumer of Pipeline.frames left the loop")

    def passthrough(self, item) -> None:
        """Other streams' packets have no place in a frame iterator."""

    def close(self, complete: bool) -> None:
        """Nothing to finish: the frames were handed over as they came."""
