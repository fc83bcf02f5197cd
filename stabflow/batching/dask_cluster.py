"""The dask executor: the same jobs on a dask.distributed cluster, an existing one or a
LocalCluster of its own."""

from __future__ import annotations

import time
import uuid
from typing import Sequence

from ..errors import UsageError
from ..suggest import exception_line
from .naming import BatchJob
from .worker import PipelineSpec, leave_ctrl_c_to_the_batch, run_file, worker_context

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

STOP_WAIT = 10.0  # seconds a stopped batch waits for its running tasks to stop


def require_distributed() -> None:
    """Refuse the dask executor, saying how to install it, where dask.distributed cannot be
    imported: checked before anything is written."""
    try:
        import dask  # noqa: F401
        import distributed  # noqa: F401
    except ImportError:
        raise UsageError("--executor dask needs dask.distributed, which is not installed "
                         "(pip install 'stabflow[dask]')") from None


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
    the inputs and the output folder under the same paths. Needs dask.distributed
    (:func:`require_distributed`)."""

    updates = None  # progress comes per file only

    def __init__(self, jobs: int | None, scheduler: str | None, preload: Sequence[str] = ()):
        # A LocalCluster's workers fork from the same server as a local pool's, which imports
        # dask.distributed too while this process imports it.
        context = None if scheduler else worker_context(["distributed", *preload])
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
                self._client.run(leave_ctrl_c_to_the_batch)
        except (OSError, TimeoutError) as error:
            raise UsageError(f"--scheduler {scheduler}: cannot connect "
                             f"({exception_line(error)})") from None
        self.jobs = jobs or max(1, sum(self._client.nthreads().values()))
        self._stop = ClusterStop(f"stabflow-stop-{uuid.uuid4().hex}")

    def submit(self, spec: PipelineSpec, job: BatchJob, measure: bool):
        return self._client.submit(run_file, spec, job, measure, self._stop, pure=False)

    def wait(self, futures: list, timeout: float) -> set:
        """The futures among ``futures`` that are done, waiting ``timeout`` seconds at most
        for the first."""
        from distributed import wait

        try:
            return set(wait(futures, timeout=timeout, return_when="FIRST_COMPLETED").done)
        except TimeoutError:
            return set()

    def stop(self, futures) -> None:
        """Stop now: the running files end at their next frame, their runners removing the
        temporary outputs, within ``STOP_WAIT`` seconds (a task cannot be interrupted, and
        cancelling a running one leaves its worker busy until the nanny kills it); the
        rest are cancelled."""
        from distributed import Event, wait

        Event(self._stop.name, client=self._client).set()
        try:
            wait(list(futures), timeout=STOP_WAIT)
        except TimeoutError:
            pass
        # A finished future keeps its result for the report; cancelling would release it.
        self._client.cancel([future for future in futures if not future.done()], force=True)

    def close(self) -> None:
        self._client.close()
        if self._cluster is not None:
            self._cluster.close()
