"""The local executor: a process pool of worker processes on this machine."""

from __future__ import annotations

from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from typing import Sequence

from .naming import BatchJob
from .worker import PipelineSpec, run_file, start_worker, worker_context


class LocalExecutor:
    """A process pool of ``jobs`` workers on this machine. They share one stop (a
    multiprocessing Event, handed over by the pool's initializer) that every file they run
    honours, and send their files' fps to :attr:`updates`."""

    def __init__(self, jobs: int, preload: Sequence[str] = ()):
        context = worker_context(preload)
        self.jobs = jobs
        self.updates = context.Queue()
        self._stop = context.Event()
        self._pool = ProcessPoolExecutor(jobs, mp_context=context, initializer=start_worker,
                                         initargs=(self.updates, self._stop))

    def submit(self, spec: PipelineSpec, job: BatchJob, measure: bool) -> Future:
        return self._pool.submit(run_file, spec, job, measure)

    def wait(self, futures: list[Future], timeout: float) -> set[Future]:
        """The futures among ``futures`` that are done, waiting ``timeout`` seconds at most
        for the first."""
        return wait(futures, timeout=timeout, return_when=FIRST_COMPLETED).done

    def stop(self, futures) -> None:
        """Stop now: files not started are cancelled; the running ones end at their next frame
        (their runners remove the temporary outputs) and return their results; the workers
        are joined."""
        self._stop.set()
        self._pool.shutdown(wait=True, cancel_futures=True)

    def close(self) -> None:
        self._pool.shutdown(wait=True)
        self.updates.close()
