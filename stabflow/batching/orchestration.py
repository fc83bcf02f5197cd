"""The batch itself: plan the files, refuse what would be lost, run them on an executor, keep
every file's result (also when stopped) and write the report."""

from __future__ import annotations

import os
import queue
import tempfile
import threading
import time
from pathlib import Path
from typing import Iterable, Sequence

from .. import bus as messages
from ..engine.threads import cores
from ..errors import MediaError, UsageError, check_stop
from ..files import partials_of
from ..suggest import exception_line
from .dask_cluster import DaskExecutor, require_distributed
from .local_pool import LocalExecutor
from .naming import DEFAULT_TEMPLATE, BatchJob, plan
from .progress import Tracker
from .results import STOPPED, BatchReport, FileResult
from .state import BatchState
from .worker import PipelineSpec, preload, threaded

EXECUTORS = ("local", "dask")


def batch(inputs: Iterable[str | os.PathLike], output_dir: str | os.PathLike,
          pipeline: str | os.PathLike | None = None, overrides: Sequence[str] = (),
          plugins: Sequence[str] = (), *, jobs: int | None = None, recursive: bool = False,
          template: str = DEFAULT_TEMPLATE, resume: bool = False, overwrite: bool = False,
          dry_run: bool = False, executor: str = "local", scheduler: str | None = None,
          file_plugins: bool = True, metrics: bool = False, bus: messages.Bus | None = None,
          stop: threading.Event | None = None) -> BatchReport:
    """Stabilize every input into ``output_dir`` with one pipeline; returns the report (also
    written to ``output_dir/stabflow-report.json``). ``jobs`` files at once (default: the
    number of cores; with ``scheduler``, the cluster's worker threads); with ``metrics`` each
    output's measures (:mod:`stabflow.metrics`) go in its result. Outputs that exist already
    are refused unless ``overwrite`` (replace them) or ``resume`` (skip those up to date, do
    the rest again). With ``dry_run`` nothing is written: the report says which files would be
    done (``planned``) and, with ``resume``, which skipped.

    Raises only for what stops the whole batch before it starts (a bad pipeline, no inputs, a
    clash of output names, existing outputs, an output folder that cannot be written, a
    missing dask), leaving nothing written, and, after stopping its workers,
    :class:`~stabflow.errors.Stopped` once ``stop`` is set (or KeyboardInterrupt); a file's
    own failure is in its result."""
    started = time.perf_counter()
    if executor not in EXECUTORS:
        raise UsageError(f"--executor {executor}: unknown (choose {' or '.join(EXECUTORS)})")
    if scheduler and executor != "dask":
        raise UsageError("--scheduler only applies to --executor dask")
    if executor == "dask":
        require_distributed()
    bus = bus or messages.Bus()
    spec = PipelineSpec(None if pipeline is None else str(pipeline), tuple(overrides),
                        tuple(plugins), file_plugins)
    config = spec.load()  # also checks the pipeline before any file
    settings = config.settings_digest()
    output_dir = Path(output_dir)
    work = plan(list(inputs), output_dir, template, recursive)
    if not work:
        raise UsageError("no input files found")
    if not (overwrite or resume):
        _refuse_existing(work)
    state = BatchState(output_dir)
    results = {job: FileResult(str(job.input), str(job.output), "skipped") for job in work
               if resume and state.current(job, settings)}
    todo = [job for job in work if job not in results]
    if dry_run:
        return BatchReport([results.get(job) or FileResult(str(job.input), str(job.output),
                                                           "planned") for job in work],
                           time.perf_counter() - started, settings)
    remote = executor == "dask" and scheduler
    if not (remote and jobs is None):  # a cluster of its own has as many as its threads
        jobs = max(1, jobs or cores())
    if not remote:  # threads for this machine's cores
        spec = threaded(spec, config, jobs)
    runner = None
    if todo:  # before anything is written: a cluster that cannot be reached leaves nothing
        runner = DaskExecutor(jobs, scheduler, preload(config)) if executor == "dask" \
            else LocalExecutor(jobs, preload(config))
    try:
        _writable_folder(output_dir)
    except BaseException:
        if runner is not None:
            runner.close()
        raise
    tracker = Tracker(bus, len(work), runner.jobs if runner is not None else 1)
    for job in results:
        tracker.finished(results[job], 0.0)
    try:
        if runner is not None:
            try:
                _run_all(runner, spec, todo, results, state, settings, tracker, metrics, stop)
            finally:
                runner.close()
                for job in todo:  # what a stopped run, or a killed worker, left beside it
                    if results[job].status != "done":
                        _remove_partials(job.output)
    finally:  # an interrupted batch reports too: what was done, and what was not
        report = BatchReport([results[job] for job in work], time.perf_counter() - started,
                             settings)
        report.write(output_dir)
    return report


def _refuse_existing(work: list[BatchJob]) -> None:
    """Refuse a batch some of whose outputs exist (without ``overwrite`` or ``resume``), so
    that running it twice does not quietly replace them."""
    existing = [job.output for job in work if job.output.exists()]
    if existing:
        raise UsageError(f"{existing[0]}: already exists ({len(existing)} of the {len(work)} "
                         "outputs do); use --overwrite to replace them or --resume to skip "
                         "those up to date")


def _writable_folder(output_dir: Path) -> None:
    """Create ``output_dir`` and check that files can be created in it (an unnamed temporary
    file, gone when closed), so that a folder that cannot take the outputs is one clear error
    before any file starts, not a failure of every file."""
    try:
        output_dir.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=output_dir).close()
    except OSError as error:
        raise MediaError(f"{output_dir}: the outputs cannot be written there "
                         f"({error.strerror or exception_line(error)})") from None


def _run_all(runner, spec, todo, results, state, settings, tracker, measure, stop) -> None:
    """Keep ``runner.jobs`` files in flight until every one is done; once ``stop`` is set (or
    on Ctrl-C), stop the workers, keep what the running files returned (interrupted, or done
    if they had finished), mark the rest interrupted, and raise."""
    pending = list(reversed(todo))
    running: dict = {}

    def finish(job: BatchJob, result: FileResult, since: float) -> None:
        results[job] = result
        if result.status == "done":
            state.record(job, settings)
        else:
            state.forget(job)
        tracker.finished(result, time.perf_counter() - since, job.name)

    try:
        while pending or running:
            check_stop(stop)
            while pending and len(running) < runner.jobs:
                job = pending.pop()
                running[runner.submit(spec, job, measure)] = (job, time.perf_counter())
                tracker.started(job.name)
            done = runner.wait(list(running), 0.5)
            check_stop(stop)  # a worker killed by the signal that stops the batch: interrupted
            for future in done:
                job, since = running.pop(future)
                finish(job, _result(future, job), since)
            _pass_on_fps(runner.updates, tracker)
    except BaseException:
        runner.stop(list(running))
        for future, (job, since) in running.items():
            result = _stopped_result(future)
            if result is not None:  # it ended on the stop, or finished before it
                finish(job, result, since)
        for job in todo:
            results.setdefault(job, FileResult(str(job.input), str(job.output), "interrupted",
                                               error=STOPPED))
        raise


def _pass_on_fps(updates, tracker: Tracker) -> None:
    """The workers' ``(file name, fps)`` updates so far (a local pool's), to ``tracker``."""
    while updates is not None:
        try:
            name, fps = updates.get_nowait()
        except (queue.Empty, OSError, EOFError):
            break
        tracker.fps(name, fps)


def _result(future, job: BatchJob) -> FileResult:
    """A finished job's result; a worker that died (killed, out of memory) fails its file."""
    try:
        return future.result()
    except Exception as error:  # noqa: BLE001 - the worker itself failed
        return FileResult(str(job.input), str(job.output), "failed",
                          error=f"worker failed: {exception_line(error)}")


def _stopped_result(future) -> FileResult | None:
    """The result a running file's worker returned after the batch stopped it (interrupted;
    done if it had already finished), or None: cancelled, still running, or its worker
    killed."""
    if not future.done() or future.cancelled():
        return None
    try:
        result = future.result()
    except BaseException:  # noqa: BLE001 - a worker killed on the stop: the file is interrupted
        return None
    return result if isinstance(result, FileResult) else None


def _remove_partials(output: Path) -> None:
    """The hidden temporary files a stopped run of ``output`` may have left beside it."""
    for leftover in partials_of(output):
        leftover.unlink(missing_ok=True)
