"""How a run shares the machine's cores: the detect thread yields to the encoder, and the
libraries' own thread pools (OpenCV, BLAS) are held at one thread while any run is going."""

from __future__ import annotations

import os
import sys
import threading
from contextlib import contextmanager

import cv2
from threadpoolctl import threadpool_limits


def yield_to_the_encoder() -> None:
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


def one_thread_per_library_call():
    """Run with BLAS and OpenCV single-threaded. The run already keeps a thread per step busy
    and the encoder takes every core; stages multiply small matrices and detect on small
    proxies, where extra workers only wake and spin on the encoder's cores (BLAS: 6.7 CPU-s
    over a 164-frame 1080p clip; OpenCV: SIFT on the 240 px proxy takes 20% more CPU on two
    threads than on one, k-means 2.7 times as much, and the 1080p warp gains no CPU time)."""
    return _LIBRARY_THREADS.single()


def cores() -> int:
    """The cores this process may run on (its affinity, where the system tells it)."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0)) or 1
    return os.cpu_count() or 1
