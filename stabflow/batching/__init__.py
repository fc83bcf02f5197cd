"""Batch: one pipeline over many videos, on a local process pool or a Dask cluster.

:func:`batch` (``stabflow batch``, ``stabflow.batch``) finds the inputs (files, globs, folders),
names each output from a template under the output folder, and runs the pipeline on every file
as one job: a file's analysis and rendering stay in one worker process. A failing file never
stops the others; its error is kept in the report. Outputs appear under their final name only
when complete (the runner writes a hidden temporary file beside it and renames it at the end).
Outputs that exist already are refused unless the batch is to overwrite or resume them.

The package's rooms, in the order a batch goes through them:

- :mod:`.discovery`: which files a batch takes (files, folders' videos, globs);
- :mod:`.naming`: each input's output name (the ``--name`` template) and the jobs;
- :mod:`.state`: the resume state, what made each output;
- :mod:`.worker`: one file's run in a worker process, and what that process is given;
- :mod:`.local_pool` and :mod:`.dask_cluster`: the two executors;
- :mod:`.orchestration`: :func:`batch` itself;
- :mod:`.progress`: files done, their fps and the ETA, on the bus;
- :mod:`.results`: each file's result and the report.
"""

from .discovery import VIDEO_SUFFIXES, find_inputs
from .naming import DEFAULT_TEMPLATE, BatchJob, plan
from .orchestration import EXECUTORS, batch
from .progress import FileProgress
from .results import REPORT_NAME, STOPPED, BatchReport, FileResult
from .state import STATE_NAME

__all__ = ["batch", "plan", "find_inputs", "BatchJob", "BatchReport", "FileResult",
           "FileProgress", "DEFAULT_TEMPLATE", "EXECUTORS", "REPORT_NAME", "STATE_NAME",
           "STOPPED", "VIDEO_SUFFIXES"]
