"""Batch throughput: files per minute of ``stabflow batch`` over a set of short generated clips,
with one job, with two, and with the same jobs on a dask LocalCluster (issue 10's targets:
two jobs at least 1.6 times one job's rate on two cores; the cluster within 15 % of the local
pool). Each configuration is the command a user runs, a process of its own whose start-up
(the interpreter, the workers' imports, the cluster) is inside its time; each runs
``--repeat`` times, interleaved; figures are medians.

One job alone runs its decoder and encoder on every core, as ``stabflow batch -j 1`` does, so
it keeps more than one core busy; the table also has one job with one thread each (what each
of two jobs runs with) and, where /proc/stat is there, how many cores each configuration kept
busy.

Usage: ``python bench/batch.py [--files 8] [--frames 90] [--size 480x360] [--repeat 3]
[--pipeline fast] [--out bench-out/batch]``
"""

from __future__ import annotations

import argparse
import os
import shlex
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bench.clips import GeneratedSpec, generate  # noqa: E402
from bench.tools import compile_product  # noqa: E402
from stabflow.config import preset_path  # noqa: E402

SINGLE = "local, 1 job, single-threaded"
CONFIGURATIONS = {"local, 1 job": ["-j", "1"],
                  SINGLE: ["-j", "1", "--set", "source.threads=1", "--set", "sink.threads=1"],
                  "local, 2 jobs": ["-j", "2"],
                  "dask LocalCluster, 2 workers": ["-j", "2", "--executor", "dask"]}


def busy_seconds() -> float | None:
    """CPU seconds the whole machine has spent busy (user, nice, system, irq), from
    /proc/stat; None where there is none."""
    try:
        with open("/proc/stat") as stat:
            ticks = [int(v) for v in stat.readline().split()[1:]]
    except OSError:
        return None
    return (sum(ticks) - ticks[3] - ticks[4]) / os.sysconf("SC_CLK_TCK")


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
    compile_product()
    inputs = args.out / "inputs"
    for index in range(args.files):
        spec = GeneratedSpec(f"clip{index:02d}", "pan", width, height, frames=args.frames,
                             pan=(1.0, 0.3), seed=100 + index)
        generate(spec, inputs)
    pipeline = preset_path(args.pipeline)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(  # this checkout's stabflow
        filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))}
    seconds = {name: [] for name in CONFIGURATIONS}
    cores = {name: [] for name in CONFIGURATIONS}
    for _ in range(args.repeat):
        for name, options in CONFIGURATIONS.items():
            output = args.out / "outputs"
            shutil.rmtree(output, ignore_errors=True)
            command = [sys.executable, "-m", "stabflow", "batch", str(pipeline), str(inputs),
                       "-o", str(output), "--quiet", *options]
            busy, started = busy_seconds(), time.perf_counter()
            done = subprocess.run(command, capture_output=True, text=True, env=env)
            seconds[name].append(time.perf_counter() - started)
            if busy is not None:
                cores[name].append((busy_seconds() - busy) / seconds[name][-1])
            if done.returncode:
                raise SystemExit(f"{name}: {shlex.join(command)} failed ({done.returncode}): "
                                 f"{done.stderr.strip()[-500:]}")
    print(f"## Batch throughput: {args.files} clips of {args.frames} frames at {args.size}, "
          f"pipeline {args.pipeline}, median of {args.repeat}\n")
    print("| configuration | seconds | files per minute | vs 1 job | cores busy |")
    print("|---|---|---|---|---|")
    base = statistics.median(seconds["local, 1 job"])
    rates = {}
    for name, values in seconds.items():
        median = statistics.median(values)
        rates[name] = args.files * 60 / median
        busy = f"{statistics.median(cores[name]):.2f}" if cores[name] else "—"
        print(f"| {name} | {median:.1f} | {rates[name]:.1f} | {base / median:.2f}x | {busy} |")
    one, two = rates["local, 1 job"], rates["local, 2 jobs"]
    dask = rates["dask LocalCluster, 2 workers"]
    print(f"\n- {'PASS' if two >= 1.6 * one else 'FAIL'} two jobs ≥ 1.6× one job's rate: "
          f"{two / one:.2f}×")
    print(f"- {'PASS' if two >= 1.6 * rates[SINGLE] else 'FAIL'} two jobs ≥ 1.6× the rate of "
          f"one single-threaded job (what each of them runs with): {two / rates[SINGLE]:.2f}×")
    print(f"- {'PASS' if dask >= 0.85 * two else 'FAIL'} the LocalCluster within 15 % of the "
          f"local pool: {dask / two:.2f}×")


if __name__ == "__main__":
    main()
