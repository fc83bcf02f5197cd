"""Batch: one pipeline over many videos, on a local process pool or a Dask cluster.

:func:`batch` (``stabflow batch``) finds the inputs (files, globs, folders), names each output
from a template under the output folder, and runs the pipeline on every file as one job: a
file's analysis and rendering stay in one worker process. A failing file never stops the others;
its error is kept in the report. Outputs appear under their final name only when complete (the
runner writes a hidden temporary file beside it and renames it at the end).

A state file in the output folder (:data:`STATE_NAME`) records every finished file: its input's
size and modification time, the pipeline's settings (:meth:`stabflow.config.PipelineConfig.settings_digest`) and the output's size
and modification time. With ``resume`` a file whose record still matches is skipped; every other
file (new, changed, failed or interrupted) is done again.
"""

from __future__ import annotations

import glob
import importlib.util
import json
import os
import queue
import signal
import threading
import time
import uuid
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Iterable, Sequence

from . import bus as messages
from .errors import StabflowError, StopFlag, Stopped, UsageError, check_stop
from .files import partials_of, write_atomically
from .suggest import exception_line, one_line

#: Containers a folder is searched for (case-insensitive); files named explicitly or matched by
#: a glob are taken whatever their suffix.
VIDEO_SUFFIXES = frozenset({".mp4", ".m4v", ".mov", ".mkv", ".webm", ".avi", ".mts", ".m2ts",
                            ".ts", ".mpg", ".mpeg", ".wmv", ".flv", ".3gp", ".mxf", ".y4m"})
STATE_NAME = ".stabflow-batch.json"  # in the output folder: what was done, for resume
REPORT_NAME = "stabflow-report.json"  # in the output folder: every file of the last batch
DEFAULT_TEMPLATE = "{dir}/{name}"  # the input's path below its root, container kept
EXECUTORS = ("local", "dask")


@dataclass(frozen=True)
class BatchJob:
    """One file to do: its input, its output and how reports name it (the input's path below the
    root it was found under, with ``/``)."""

    input: Path
    output: Path
    name: str


@dataclass
class FileResult:
    """What became of one file. ``status``: ``done``, ``failed``, ``skipped`` (resume: already
    up to date), ``planned`` (dry run) or ``interrupted``."""

    input: str
    output: str
    status: str
    frames: int | None = None
    seconds: float | None = None
    fps: float | None = None
    crop: dict | None = None
    error: str | None = None
    metrics: dict | None = None  # with metrics: stabflow.metrics.compare(input, output)


@dataclass
class BatchReport:
    """Every file of a batch, in input order, and the batch's wall time."""

    files: list[FileResult]
    seconds: float = 0.0
    settings: str = ""

    def count(self, status: str) -> int:
        return sum(1 for result in self.files if result.status == status)

    @property
    def failed(self) -> int:
        return self.count("failed") + self.count("interrupted")

    def as_dict(self) -> dict:
        return {"seconds": self.seconds, "settings": self.settings,
                "done": self.count("done"), "failed": self.count("failed"),
                "skipped": self.count("skipped"), "interrupted": self.count("interrupted"),
                "files": [asdict(result) for result in self.files]}

    def line(self) -> str:
        parts = [f"{self.count(s)} {s}" for s in ("done", "skipped", "failed", "interrupted",
                                                    "planned") if self.count(s)]
        return f"{len(self.files)} files in {self.seconds:.1f} s: {', '.join(parts) or 'nothing'}"


@dataclass(frozen=True)
class FileProgress(messages.Message):
    """A batch's progress: ``done`` files of ``total`` (failed and skipped ones included), the
    fps of the files being worked on now, and the estimated seconds left (None until a file
    has finished)."""

    done: int
    total: int
    failed: int
    current: dict = field(default_factory=dict)  # file name -> its frames per second now
    eta: float | None = None
    finished: FileResult | None = None  # the file whose end this message reports, if any


@dataclass(frozen=True)
class PipelineSpec:
    """A pipeline as a worker builds it: the file (None: the default), ``--set`` overrides and
    plugins. Picklable, so it travels to worker processes and Dask workers."""

    path: str | None = None
    overrides: tuple[str, ...] = ()
    plugins: tuple[str, ...] = ()
    file_plugins: bool = True

    def load(self):
        from .config import load_pipeline

        return load_pipeline(self.path, list(self.overrides), list(self.plugins),
                             file_plugins=self.file_plugins)


def find_inputs(inputs: Sequence[str | os.PathLike], recursive: bool = False,
                skip: Path | None = None) -> list[tuple[Path, Path]]:
    """``(file, root)`` for every input: a file as given (its root: its folder), a folder's
    videos (:data:`VIDEO_SUFFIXES`; its subfolders too with ``recursive``; hidden files never),
    or a glob's files (its root: the folder before the first wildcard; ``**`` with
    ``recursive``). Files under ``skip`` (the output folder) are left out, so outputs inside the
    input tree are never taken for inputs. In order, each file once."""
    found: dict[Path, tuple[Path, Path]] = {}
    skip = skip.resolve() if skip is not None else None
    for item in inputs:
        text = os.fspath(item)
        path = Path(text)
        if path.is_dir():
            pattern = "**/*" if recursive else "*"
            candidates = sorted(p for p in path.glob(pattern) if p.is_file()
                                and p.suffix.lower() in VIDEO_SUFFIXES
                                and not any(part.startswith(".")
                                            for part in p.relative_to(path).parts))
            root = path
        elif path.is_file():
            candidates, root = [path], path.parent
        elif glob.has_magic(text):
            candidates = sorted(Path(p) for p in glob.glob(text, recursive=recursive)
                                if Path(p).is_file())
            root = _glob_root(text)
        else:
            raise UsageError(f"{text}: no such file or folder")
        if not candidates and not path.is_dir():
            raise UsageError(f"{text}: matches no file")
        for candidate in candidates:
            resolved = candidate.resolve()
            if skip is not None and resolved.is_relative_to(skip):
                continue
            found.setdefault(resolved, (candidate, root))
    return list(found.values())


def _threaded(spec: PipelineSpec, config, jobs: int) -> PipelineSpec:
    """``spec`` with the decoder and encoder threads of each job set to the cores each of
    ``jobs`` jobs has (one, when there are as many jobs as cores: the files themselves then
    keep every core busy, without threads waiting on each other), unless the settings give
    them and the stages have a ``threads`` property. The settings digest is taken before:
    threads are how a file is done, not what was asked (x264's bytes do depend on them)."""
    threads = max(1, (os.cpu_count() or 1) // jobs)
    if jobs == 1:
        return spec
    given = {text.split("=", 1)[0].removeprefix("stages.") for text in spec.overrides}
    extra = tuple(f"{kind}.threads={threads}" for kind in ("source", "sink")
                  if f"{kind}.threads" not in given and "threads" in {
                      prop.name for prop in config.stages[kind].info.cls.properties})
    return PipelineSpec(spec.path, spec.overrides + extra, spec.plugins, spec.file_plugins)


def _preload(config) -> list[str]:
    """What the worker processes of this machine import before their first file: the runner,
    and the modules the pipeline's stages import at first use
    (:attr:`stabflow.Stage.lazy_imports`)."""
    lazy = [module for stage in config.stages.values() for module in stage.info.cls.lazy_imports]
    return ["stabflow.engine.pipeline", *dict.fromkeys(lazy)]


def _glob_root(pattern: str) -> Path:
    """The folder part of a glob before its first wildcard."""
    parts = Path(pattern).parts
    fixed = []
    for part in parts:
        if glob.has_magic(part):
            break
        fixed.append(part)
    return Path(*fixed) if fixed else Path(".")


def plan(inputs: Sequence[str | os.PathLike], output_dir: str | os.PathLike,
         template: str = DEFAULT_TEMPLATE, recursive: bool = False) -> list[BatchJob]:
    """The jobs of a batch: each input (:func:`find_inputs`) with its output, ``output_dir`` /
    ``template`` filled with ``{dir}`` (the input's folder below its root), ``{stem}``,
    ``{suffix}`` (with its dot) and ``{name}`` (stem and suffix). Two inputs named to one
    output, or an output that is its input, are refused."""
    output_dir = Path(output_dir)
    jobs, claimed = [], {}
    for file, root in find_inputs(inputs, recursive, skip=output_dir):
        relative = file.resolve().relative_to(root.resolve())
        fields = {"dir": relative.parent.as_posix().strip("."), "stem": file.stem,
                  "suffix": file.suffix, "name": file.name}
        try:
            rendered = template.format(**fields)
        except (KeyError, IndexError, ValueError) as error:
            raise UsageError(f"--name {template!r}: {exception_line(error)} (fields: "
                             f"{', '.join('{' + key + '}' for key in fields)})") from None
        output = output_dir / rendered.lstrip("/")
        resolved = output.resolve()
        if resolved == file.resolve():
            raise UsageError(f"{file}: its output would be the input itself")
        if resolved in claimed:
            raise UsageError(f"{claimed[resolved]} and {file} would both be written to "
                             f"{output}; use a --name template with {{dir}}")
        claimed[resolved] = file
        jobs.append(BatchJob(file, output, relative.as_posix()))
    return jobs


class BatchState:
    """The state file: for each output (by path below the output folder), what made it."""

    def __init__(self, output_dir: Path):
        self.path = output_dir / STATE_NAME
        self.entries: dict[str, dict] = {}
        try:
            data = json.loads(self.path.read_text())
            if isinstance(data, dict) and isinstance(data.get("files"), dict):
                self.entries = data["files"]
        except (OSError, ValueError):
            pass  # no state yet, or unreadable: every file is done again
        self._root = output_dir

    def _key(self, job: BatchJob) -> str:
        return job.output.resolve().relative_to(self._root.resolve()).as_posix() \
            if job.output.resolve().is_relative_to(self._root.resolve()) else str(job.output)

    def current(self, job: BatchJob, settings: str) -> bool:
        """Whether ``job``'s output is complete and up to date: recorded for this input (same
        size and modification time), these settings, and still as written."""
        entry = self.entries.get(self._key(job))
        if not entry or entry.get("settings") != settings:
            return False
        return entry.get("input") == _stamp(job.input) and entry.get("output") == \
            _stamp(job.output)

    def record(self, job: BatchJob, settings: str) -> None:
        self.entries[self._key(job)] = {"source": str(job.input), "settings": settings,
                                        "input": _stamp(job.input), "output": _stamp(job.output)}
        self._save()

    def forget(self, job: BatchJob) -> None:
        if self.entries.pop(self._key(job), None) is not None:
            self._save()

    def _save(self) -> None:
        _write_json(self.path, {"version": 1, "files": self.entries})


def _stamp(path: Path) -> list | None:
    """[size, mtime in ns] of a file, or None if it is not there."""
    try:
        stat = path.stat()
    except OSError:
        return None
    return [stat.st_size, stat.st_mtime_ns]


# -- the work of one file, in a worker ---------------------------------------------------------

_PIPELINES: dict = {}  # per worker process: each spec's Pipeline, built once
_UPDATES = None  # in a local pool's worker: the queue of (file name, fps) the batch reads
_STOP: StopFlag | None = None  # in a local pool's worker: set by SIGTERM
STOPPED = "stopped before it finished"  # an interrupted file's error


def run_file(spec: PipelineSpec, job: BatchJob, measure: bool = False,
             stop=None) -> FileResult:
    """Run one file (in a worker). The pipeline is built once per process and spec, so plugins
    are not loaded again for every file. A failure of the file is its result, never raised;
    in a local pool, ``(name, fps)`` goes to the batch twice a second while it runs. With
    ``measure``, the output is measured against its input (:func:`stabflow.metrics.compare`).
    Once ``stop`` is set (by default, in a local pool, the worker's own, which SIGTERM sets),
    the run ends at its next frame and the file is interrupted; set while its output is
    measured, the file is done, without metrics."""
    from .engine.pipeline import Pipeline

    updates = _UPDATES
    stop = _STOP if stop is None else stop
    started = time.perf_counter()
    try:
        pipeline = _PIPELINES.get(spec)
        if pipeline is None:
            pipeline = _PIPELINES[spec] = Pipeline(spec.load())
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
        from .metrics import compare

        try:  # the output is done whatever happens here; its metrics say why they are missing
            result.metrics = compare(job.input, job.output, stop=stop).as_dict()
        except Stopped:
            result.metrics = {"error": STOPPED}
        except Exception as error:  # noqa: BLE001
            result.metrics = {"error": exception_line(error)}
    return result


def _worker_init(updates) -> None:
    """A pool worker leaves Ctrl-C to the batch, which stops it with SIGTERM: its run ends at
    the next frame (removing the temporary output) and the batch reports the file as
    interrupted."""
    global _UPDATES, _STOP
    _UPDATES = updates
    _STOP = StopFlag()
    _leave_ctrl_c_to_the_batch()
    signal.signal(signal.SIGTERM, lambda signum, frame: _STOP.set())


def _leave_ctrl_c_to_the_batch() -> None:
    """In a worker process (its main thread): ignore SIGINT, which a terminal's Ctrl-C sends to
    the whole process group; the batch stops its workers its own way."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


# -- executors -------------------------------------------------------------------------------


def _worker_context(preload: Sequence[str]):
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


class LocalExecutor:
    """A process pool of ``jobs`` workers on this machine."""

    def __init__(self, jobs: int, preload: Sequence[str] = ()):
        context = _worker_context(preload)
        self.jobs = jobs
        self.updates = context.Queue()
        self._pool = ProcessPoolExecutor(jobs, mp_context=context, initializer=_worker_init,
                                         initargs=(self.updates,))

    def submit(self, spec: PipelineSpec, job: BatchJob, measure: bool) -> Future:
        return self._pool.submit(run_file, spec, job, measure)

    def stop(self, futures) -> None:
        """Stop now: queued files are cancelled, running ones are told to stop (SIGTERM: their
        runners remove the temporary outputs) and waited for, ``STOP_WAIT`` seconds at most."""
        # The pool has no public way to stop its workers before Python 3.14's
        # terminate_workers(); its process table goes when it shuts down, so read it first.
        processes = list((getattr(self._pool, "_processes", None) or {}).values())
        self._pool.shutdown(wait=False, cancel_futures=True)
        for process in processes:
            if process.is_alive():
                process.terminate()
        wait(list(futures), timeout=STOP_WAIT)

    def close(self) -> None:
        self._pool.shutdown(wait=True)
        self.updates.close()


# What the workers of a LocalCluster we start leave out: the statistical profiler that samples
# every thread's stack each 10 ms and the GIL monitor (a file's runner has several threads),
# and the nanny's MALLOC_TRIM_THRESHOLD_, with which glibc maps and unmaps every frame-sized
# buffer anew (it keeps the thread-count variables of dask's default).
QUIET_WORKERS = {
    "distributed.worker.profile.enabled": False,
    "distributed.admin.system-monitor.gil.enabled": False,
    "distributed.nanny.pre-spawn-environ": {
        "OMP_NUM_THREADS": 1, "MKL_NUM_THREADS": 1, "OPENBLAS_NUM_THREADS": 1},
}


STOP_WAIT = 10.0  # seconds a stopped batch waits for its running files to stop


class ClusterStop:
    """A dask batch's stop as its tasks see it: the distributed.Event of that name, asked at
    most twice a second (each question is a round trip to the scheduler). It travels with the
    task as its name; one batch's stop leaves other work on the cluster alone."""

    def __init__(self, name: str):
        self.name = name
        self._set = False
        self._asked = -1.0

    def __getstate__(self):
        return {"name": self.name}

    def __setstate__(self, state):
        self.__init__(state["name"])

    def is_set(self) -> bool:
        now = time.monotonic()
        if not self._set and (self._asked < 0 or now - self._asked >= 0.5):
            from distributed import Event

            self._asked = now
            self._set = Event(self.name).is_set()
        return self._set


class DaskExecutor:
    """The same jobs on a dask.distributed cluster: an existing one (``scheduler``, as
    ``tcp://host:port``; ``jobs`` None: as many files at once as its workers have threads) or,
    without it, a LocalCluster of ``jobs`` single-threaded worker processes. Workers must see
    the inputs and the output folder under the same paths."""

    updates = None  # progress comes per file only

    def __init__(self, jobs: int | None, scheduler: str | None, preload: Sequence[str] = ()):
        if importlib.util.find_spec("distributed") is None:
            raise UsageError("--executor dask needs dask.distributed: pip install "
                             "'stabflow[dask]'")
        # A LocalCluster's workers fork from the same server as a local pool's, which imports
        # dask.distributed too while this process imports it.
        context = None if scheduler else _worker_context(["distributed", *preload])
        import dask
        from distributed import Client, LocalCluster

        self._cluster = None
        try:
            if scheduler:
                self._client = Client(scheduler, timeout=10)
            else:
                with dask.config.set({**QUIET_WORKERS, "distributed.worker.multiprocessing-"
                                      "method": context.get_start_method()}):
                    self._cluster = LocalCluster(n_workers=jobs, threads_per_worker=1,
                                                 processes=True, dashboard_address=None)
                self._client = Client(self._cluster)
                # Its workers are in this terminal's process group: Ctrl-C is the batch's.
                self._client.run(_leave_ctrl_c_to_the_batch)
        except (OSError, TimeoutError) as error:
            raise UsageError(f"--scheduler {scheduler}: cannot connect "
                             f"({exception_line(error)})") from None
        self.jobs = jobs or max(1, sum(self._client.nthreads().values()))
        self._stop = ClusterStop(f"stabflow-stop-{uuid.uuid4().hex}")

    def submit(self, spec: PipelineSpec, job: BatchJob, measure: bool):
        return self._client.submit(run_file, spec, job, measure, self._stop, pure=False)

    def stop(self, futures) -> None:
        """Stop now: the running files end at their next frame, their runners removing the
        temporary outputs, within ``STOP_WAIT`` seconds (a task cannot be interrupted, and
        cancelling a running one leaves its worker busy until the nanny kills it); the
        rest are cancelled."""
        from distributed import Event, wait as dask_wait

        Event(self._stop.name, client=self._client).set()
        try:
            dask_wait(list(futures), timeout=STOP_WAIT)
        except TimeoutError:
            pass
        # A finished future keeps its result for the report; cancelling would release it.
        self._client.cancel([future for future in futures if not future.done()], force=True)

    def close(self) -> None:
        self._client.close()
        if self._cluster is not None:
            self._cluster.close()


# -- the batch -------------------------------------------------------------------------------


def batch(inputs: Iterable[str | os.PathLike], output_dir: str | os.PathLike,
          pipeline: str | os.PathLike | None = None, overrides: Sequence[str] = (),
          plugins: Sequence[str] = (), *, jobs: int | None = None, recursive: bool = False,
          template: str = DEFAULT_TEMPLATE, resume: bool = False, dry_run: bool = False,
          executor: str = "local", scheduler: str | None = None, file_plugins: bool = True,
          metrics: bool = False, bus: messages.Bus | None = None,
          stop: threading.Event | None = None) -> BatchReport:
    """Stabilize every input into ``output_dir`` with one pipeline; returns the report (also
    written to ``output_dir/stabflow-report.json``). ``jobs`` files at once (default: the
    number of cores; with ``scheduler``, the cluster's worker threads); with ``metrics`` each
    output's measures (:mod:`stabflow.metrics`) go in its result. Raises only for what stops
    the whole batch before it starts (a bad pipeline, no inputs, a clash of output names),
    and, after stopping its workers, :class:`~stabflow.errors.Stopped` once ``stop`` is set
    (or KeyboardInterrupt); a file's own failure is in its result."""
    started = time.perf_counter()
    if executor not in EXECUTORS:
        raise UsageError(f"--executor {executor}: unknown (choose {' or '.join(EXECUTORS)})")
    if scheduler and executor != "dask":
        raise UsageError("--scheduler only applies to --executor dask")
    bus = bus or messages.Bus()
    spec = PipelineSpec(None if pipeline is None else str(pipeline), tuple(overrides),
                        tuple(plugins), file_plugins)
    config = spec.load()  # also checks the pipeline before any file
    settings = config.settings_digest()
    output_dir = Path(output_dir)
    work = plan(list(inputs), output_dir, template, recursive)
    if not work:
        raise UsageError("no input files found")
    remote = executor == "dask" and scheduler
    if not (remote and jobs is None):  # a cluster of its own has as many as its threads
        jobs = max(1, jobs or os.cpu_count() or 1)
    if not remote:  # threads for this machine's cores
        spec = _threaded(spec, config, jobs)
    results: dict[BatchJob, FileResult] = {}
    if dry_run:
        return BatchReport([FileResult(str(j.input), str(j.output), "planned") for j in work],
                           time.perf_counter() - started, settings)
    output_dir.mkdir(parents=True, exist_ok=True)
    state = BatchState(output_dir)
    todo = []
    for job in work:
        if resume and state.current(job, settings):
            results[job] = FileResult(str(job.input), str(job.output), "skipped")
        else:
            todo.append(job)
    tracker = _Tracker(bus, len(work), jobs or 1)
    for job in work:
        if job in results:
            tracker.finished(results[job], 0.0)
    try:
        if todo:
            runner = DaskExecutor(jobs, scheduler, _preload(config)) if executor == "dask" \
                else LocalExecutor(jobs, _preload(config))
            tracker.workers = runner.jobs
            try:
                _run_all(runner, spec, todo, results, state, settings, tracker, metrics, stop)
            finally:
                runner.close()
                for job in todo:  # what a stopped run may have left beside its output
                    if results[job].status == "interrupted":
                        _remove_partials(job.output)
    finally:  # an interrupted batch reports too: what was done, and what was not
        report = BatchReport([results[job] for job in work], time.perf_counter() - started,
                             settings)
        _write_report(output_dir / REPORT_NAME, report)
    return report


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
            for future in _wait_some(running, runner.updates, tracker):
                job, since = running.pop(future)
                finish(job, _result(future, job), since)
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


def _wait_some(running: dict, updates, tracker) -> set:
    """The futures that finished, waiting at most half a second, meanwhile passing the workers'
    fps updates on to ``tracker``."""
    futures = list(running)
    if hasattr(futures[0], "done") and isinstance(futures[0], Future):
        done, _ = wait(futures, timeout=0.5, return_when=FIRST_COMPLETED)
    else:  # dask futures
        from distributed import wait as dask_wait

        try:
            done = set(dask_wait(futures, timeout=0.5, return_when="FIRST_COMPLETED").done)
        except TimeoutError:
            done = set()
    while updates is not None:
        try:
            name, fps = updates.get_nowait()
        except (queue.Empty, OSError, EOFError):
            break
        tracker.fps(name, fps)
    return done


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


def _write_report(path: Path, report: BatchReport) -> None:
    _write_json(path, report.as_dict())


def _write_json(path: Path, data: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    write_atomically(path, lambda out: json.dump(data, out, indent=1))


class _Tracker:
    """Counts files and posts :class:`FileProgress` on the bus: done of total, the running
    files' fps, and an ETA from the mean time per file so far over the workers."""

    def __init__(self, bus: messages.Bus, total: int, workers: int):
        self.bus, self.total, self.workers = bus, total, workers
        self.done = self.failed = 0
        self.current: dict[str, float] = {}
        self._worked: list[float] = []

    def started(self, name: str) -> None:
        self.current[name] = 0.0
        self._post()

    def fps(self, name: str, fps: float) -> None:
        if name in self.current:
            self.current[name] = fps
            self._post()

    def finished(self, result: FileResult, seconds: float, name: str | None = None) -> None:
        self.done += 1
        self.failed += result.status == "failed"
        if name is not None:
            self.current.pop(name, None)
        if result.status in ("done", "failed"):
            self._worked.append(seconds)
        self._post(result)

    def _post(self, finished: FileResult | None = None) -> None:
        eta = None
        if self._worked:
            left = self.total - self.done
            eta = sum(self._worked) / len(self._worked) * left / self.workers
        self.bus.post(FileProgress("batch", self.done, self.total, self.failed,
                                   dict(self.current), eta, finished))
