"""What became of each file of a batch, and the report of them all (``stabflow-report.json``)."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

from ..files import write_atomically

REPORT_NAME = "stabflow-report.json"  # in the output folder: every file of the last batch
STOPPED = "stopped before it finished"  # an interrupted file's error


@dataclass
class FileResult:
    """What became of one file. ``status``: ``done``, ``failed``, ``skipped`` (resume: already
    up to date), ``planned`` (dry run: it would be done) or ``interrupted``."""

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

    def write(self, output_dir: Path) -> None:
        """Into ``output_dir``/:data:`REPORT_NAME`, replacing the last batch's."""
        write_atomically(output_dir / REPORT_NAME,
                         lambda out: json.dump(self.as_dict(), out, indent=1))
