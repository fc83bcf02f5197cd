"""Each input's output: a name from a template under the output folder, and the batch's jobs."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

from ..errors import UsageError
from ..suggest import exception_line
from .discovery import find_inputs

DEFAULT_TEMPLATE = "{dir}/{name}"  # the input's path below its root, container kept


@dataclass(frozen=True)
class BatchJob:
    """One file to do: its input, its output and how reports name it (the input's path below the
    root it was found under, with ``/``)."""

    input: Path
    output: Path
    name: str


def plan(inputs: Sequence[str | os.PathLike], output_dir: str | os.PathLike,
         template: str = DEFAULT_TEMPLATE, recursive: bool = False) -> list[BatchJob]:
    """The jobs of a batch: each input (:func:`~stabflow.batching.discovery.find_inputs`) with
    its output, ``output_dir`` / ``template`` filled with ``{dir}`` (the input's folder below its
    root), ``{stem}``, ``{suffix}`` (with its dot) and ``{name}`` (stem and suffix). Two inputs
    named to one output, or an output that is its input, are refused."""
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
