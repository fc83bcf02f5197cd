"""A batch's progress on the bus: files done of total, the running files' fps, and the ETA."""

from __future__ import annotations

from dataclasses import dataclass, field

from .. import bus as messages
from .results import FileResult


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


class Tracker:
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
