"""Batch throughput: files per minute of ``stabflow.batch`` over a set of short generated clips,
with one job, with two, and with the same jobs on a dask LocalCluster (issue 10's targets:
two jobs at least 1.6 times one job's rate on two cores; the cluster within 15 % of the local
pool). Each configuration runs ``--repeat`` times, interleaved; figures are medians.

Usage: ``python bench/batch.py [--files 8] [--frames 90] [--size 480x360] [--repeat 3]
[--pipeline fast] [--out bench-out/batch]``
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench.clips import GeneratedSpec, generate  # noqa: E402
import stabflow  # noqa: E402
from stabflow.config import preset_path  # noqa: E402

CONFIGURATIONS = {"local, 1 job": dict(jobs=1), "local, 2 jobs": dict(jobs=2),
                  "dask LocalCluster, 2 workers": dict(jobs=2, executor="dask")}


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--files", type=int, default=8)
    parser.add_argument("--frames", type=int, default=90)
    parser.add_argument("--size", default="480x360")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--pipeline", default="fast")
    parser.add_argument("--out", type=Path, default=Path("bench-out/batch"))
    args = parser.parse_args(argv)
    width, height = (int(v) for v in args.size.split("x"))
    inputs = args.out / "inputs"
    for index in range(args.files):
        spec = GeneratedSpec(f"clip{index:02d}", "pan", width, height, frames=args.frames,
                             pan=(1.0, 0.3), seed=100 + index)
        generate(spec, inputs)
    pipeline = preset_path(args.pipeline)
    seconds = {name: [] for name in CONFIGURATIONS}
    for _ in range(args.repeat):
        for name, options in CONFIGURATIONS.items():
            output = args.out / "outputs"
            shutil.rmtree(output, ignore_errors=True)
            started = time.perf_counter()
            report = stabflow.batch([inputs], output, pipeline, **options)
            seconds[name].append(time.perf_counter() - started)
            if report.failed:
                raise SystemExit(f"{name}: {report.failed} files failed")
    print(f"## Batch throughput: {args.files} clips of {args.frames} frames at {args.size}, "
          f"pipeline {args.pipeline}, median of {args.repeat}\n")
    print("| configuration | seconds | files per minute | vs 1 job |")
    print("|---|---|---|---|")
    base = statistics.median(seconds["local, 1 job"])
    rates = {}
    for name, values in seconds.items():
        median = statistics.median(values)
        rates[name] = args.files * 60 / median
        print(f"| {name} | {median:.1f} | {rates[name]:.1f} | {base / median:.2f}x |")
    two, dask = rates["local, 2 jobs"], rates["dask LocalCluster, 2 workers"]
    print(f"\n- {'PASS' if two >= 1.6 * rates['local, 1 job'] else 'FAIL'} two jobs ≥ 1.6× one "
          f"job's rate: {two / rates['local, 1 job']:.2f}×")
    print(f"- {'PASS' if dask >= 0.85 * two else 'FAIL'} the LocalCluster within 15 % of the "
          f"local pool: {dask / two:.2f}×")


if __name__ == "__main__":
    main()
