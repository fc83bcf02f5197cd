"""The resume state: what made each output, so that ``resume`` skips the outputs still up to date.

A state file in the output folder (:data:`STATE_NAME`) records every finished file: its input's
size and modification time, the pipeline's settings
(:meth:`stabflow.config.PipelineConfig.settings_digest`) and the output's size and modification
time. With ``resume`` a file whose record still matches is skipped; every other file (new,
changed, failed or interrupted) is done again.
"""

from __future__ import annotations

import json
from pathlib import Path

from ..files import write_atomically
from .naming import BatchJob

STATE_NAME = ".stabflow-batch.json"  # in the output folder: what was done, for resume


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
        write_atomically(self.path, lambda out: json.dump({"version": 1, "files": self.entries},
                                                          out, indent=1))


def _stamp(path: Path) -> list | None:
    """[size, mtime in ns] of a file, or None if it is not there."""
    try:
        stat = path.stat()
    except OSError:
        return None
    return [stat.st_size, stat.st_mtime_ns]
