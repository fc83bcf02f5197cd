"""Run one stabflow pipeline in a process of its own, so the benchmark can time it and read its
peak memory like any other tool's. Writes the run summary and the camera paths as JSON.

Usage: ``python bench/stabflow_job.py PIPELINE.yaml IN OUT RESULT.json [key=value ...]``
(the same ``Pipeline.run`` the ``stabflow run`` CLI calls, with the overrides as ``--set``).
"""

from __future__ import annotations

import json
import sys

from stabflow import Pipeline


def main(argv: list[str]) -> None:
    pipeline, source, target, result, *settings = argv
    overrides = dict(setting.split("=", 1) for setting in settings)
    summary = Pipeline.from_yaml(pipeline).run(source, target, overwrite=True, **overrides)
    data = summary.as_dict()
    data["path"] = summary.path.tolist() if summary.path is not None else None
    data["desired"] = summary.desired.tolist() if summary.desired is not None else None
    with open(result, "w") as handle:
        json.dump(data, handle)


if __name__ == "__main__":
    main(sys.argv[1:])
