"""The work of one file in a worker process, what that process is given, and how it starts.

A file's analysis and rendering stay in one worker process (:func:`run_file`); the pipeline
travels to it as a picklable :class:`PipelineSpec` and is built once per process.
"""

from __future__ import annotations

import signal
import time
from dataclasses import dataclass
from typing import Sequence

import stabflow

from .. import bus as messages
from ..engine.threads import cores
from ..errors import StabflowError, Stopped
from ..suggest import exception_line, one_line
from .naming import BatchJob
from .results import STOPPED, FileResult


@dataclass(frozen=True)
class PipelineSpec:
    """A pipeline as a worker builds it: the file (None: the default), ``--set`` overrides and
    plugins. Picklable, so it travels to worker processes and Dask workers."""

    path: str | None = None
    overrides: tuple[str, ...] = ()
    plugins: tuple[str, ...] = ()
    file_plugins: bool = True

    def load(self):
        from ..config import load_pipeline

        return load_pipeline(self.path, list(self.overrides), list(self.plugins),
                             file_plugins=self.file_plugins)


def threaded(spec: PipelineSpec, config, jobs: int) -> PipelineSpec:
    """``spec`` with the decoder, detection (``analysis.threads``) and encoder threads of each
    job set to the cores each of ``jobs`` jobs has (one, when there are as many jobs as cores:
    the files themselves then keep every core busy, without threads waiting on each other),
    unless the settings give them (and, for the source and sink, the stages have a
    ``threads`` property). The settings digest is taken before: threads are how a file is
    done, not what was asked (x264's bytes do depend on them; the motion does not)."""
    threads = max(1, cores() // jobs)
    if jobs == 1:
        return spec
    given = {text.split("=", 1)[0].removeprefix("stages.") for text in spec.overrides}
    extra = tuple(f"{kind}.threads={threads}" for kind in ("source", "sink")
                  if f"{kind}.threads" not in given and "threads" in {
                      prop.name for prop in config.stages[kind].info.cls.properties})
    if "analysis.threads" not in given:
        extra += (f"analysis.threads={threads}",)
    return PipelineSpec(spec.path, spec.overrides + extra, spec.plugins, spec.file_plugins)


def preload(config) -> list[str]:
    """What the worker processes of this machine import before their first file: the module
    :class:`stabflow.Pipeline` comes from, and the modules the pipeline's stages import at
    first use (:attr:`stabflow.Stage.lazy_imports`)."""
    lazy = [module for stage in config.stages.values() for module in stage.info.cls.lazy_imports]
    return [stabflow.Pipeline.__module__, *dict.fromkeys(lazy)]


def worker_context(preload: Sequence[str]):
    """The multiprocessing context worker processes start from: a server process (forkserver)
    where there is one, else spawn. Forking this process, whose threads (the caller's,
    OpenCV's, a decoder's) may hold locks, can leave a child deadlocked; the server is clean.
    It imports ``preload`` once, and every worker forked from it has them (a server this
    process already started keeps what it had)."""
    import multiprocessing
    from multiprocessing import forkserver

    if "forkserver" not in multiprocessing.get_all_start_methods():
        return multiprocessing.get_context("spawn")
    context = multiprocessing.get_context("forkserver")
    context.set_forkserver_preload(list(preload))
    forkserver.ensure_running()
    return context


_PIPELINES: dict = {}  # per worker process: each spec's Pipeline, built once
_UPDATES = None  # in a local pool's worker: the queue of (file name, fps) the batch reads
_STOP = None  # in a local pool's worker: the batch's stop, a multiprocessing Event


def start_worker(updates, stop) -> None:
    """A local pool worker's initializer: its files report their fps to ``updates`` and stop
    once ``stop`` (a multiprocessing Event the pool shares with every worker) is set. Ctrl-C
    is left to the batch, which sets that Event: the runs end at their next frame, removing
    their temporary outputs, and the batch reports the files as interrupted."""
    global _UPDATES, _STOP
    _UPDATES, _STOP = updates, stop
    leave_ctrl_c_to_the_batch()


def leave_ctrl_c_to_the_batch() -> None:
    """In a worker process (its main thread): ignore SIGINT, which a terminal's Ctrl-C sends to
    the whole process group; the batch stops its workers its own way."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def run_file(spec: PipelineSpec, job: BatchJob, measure: bool = False,
             stop=None) -> FileResult:
    """Run one file (in a worker). The pipeline is built once per process and spec, so plugins
    are not loaded again for every file. A failure of the file is its result, never raised;
    in a local pool, ``(name, fps)`` goes to the batch twice a second while it runs. With
    ``measure``, the output is measured against its input (:func:`stabflow.metrics.compare`).
    Once ``stop`` is set (by default, in a local pool, the batch's, :func:`start_worker`),
    the run ends at its next frame and the file is interrupted; set while its output is
    measured, the file is done, without metrics."""
    updates = _UPDATES
    stop = _STOP if stop is None else stop
    started = time.perf_counter()
    try:
        pipeline = _PIPELINES.get(spec)
        if pipeline is None:
            pipeline = _PIPELINES[spec] = stabflow.Pipeline(spec.load())
        job.output.parent.mkdir(parents=True, exist_ok=True)
        bus = messages.Bus()
        if updates is not None:
            last = [0.0]

            def forward(message: messages.Progress) -> None:
                now = time.monotonic()
                if now - last[0] >= 0.5:
                    last[0] = now
                    updates.put((job.name, message.fps))

            bus.subscribe(forward, messages.Progress)
        summary = pipeline.run(job.input, job.output, overwrite=True, bus=bus, stop=stop)
    except Stopped:
        return FileResult(str(job.input), str(job.output), "interrupted",
                          seconds=time.perf_counter() - started, error=STOPPED)
    except StabflowError as error:
        return FileResult(str(job.input), str(job.output), "failed",
                          seconds=time.perf_counter() - started, error=one_line(str(error)))
    except Exception as error:  # noqa: BLE001 - one file's bug must not end the batch
        return FileResult(str(job.input), str(job.output), "failed",
                          seconds=time.perf_counter() - started,
                          error=f"internal error: {exception_line(error)}")
    result = FileResult(str(job.input), str(job.output), "done", summary.frames,
                        summary.seconds, summary.fps, summary.crop)
    if measure:
        from ..metrics import compare

        try:  # the output is done whatever happens here; its metrics say why they are missing
            result.metrics = compare(job.input, job.output, stop=stop).as_dict()
        except Stopped:
            result.metrics = {"error": STOPPED}
        except Exception as error:  # noqa: BLE001
            result.metrics = {"error": exception_line(error)}
    return result
