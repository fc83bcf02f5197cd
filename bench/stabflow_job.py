"""Run one stabflow pipeline in a process of its own, so the benchmark can time it and read its
peak memory like any other tool's. Writes the run summary and the camera paths as JSON.

Usage: ``python bench/stabflow_job.py PIPELINE.yaml IN OUT RESULT.json [key=value ...]``
(the ``Pipeline.from_yaml(..., overrides).run`` that ``stabflow run`` calls; the
``key=value`` settings are parsed as ``--set`` parses them).
"""

from __future__ import annotations

import json
import sys

from stabflow import Pipeline


def main(argv: list[str]) -> None:
    pipeline, source, target, result, *settings = argv
    summary = Pipeline.from_yaml(pipeline, overrides=settings).run(source, target, overwrite=True)
    data = summary.as_dict()
    data["path"] = summary.path.tolist() if summary.path is not None else None
    data["desired"] = summary.desired.tolist() if summary.desired is not None else None
    with open(result, "w") as handle:
        json.dump(data, handle)


if __name__ == "__main__":
    main(sys.argv[1:])
