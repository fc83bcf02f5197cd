"""Where a run's CPU time goes: CPU-seconds per stage of one ``stabflow`` run on a clip, so
the next bottleneck is a number.

The run is the product's own (:meth:`stabflow.Pipeline.run`), with its decoder and encoder on
one thread each (``source.threads: 1``, ``sink.threads: 1``) so that their work is done on the
threads that call them. The per-frame methods of each stage are wrapped to add the CPU time of
the calling thread (:func:`time.thread_time`, so the run's threads are each counted once) to
their row; a call inside another (a motion model calling its clusterer) counts in the inner
row only. ``other`` is the rest of the process's CPU time (:func:`resource.getrusage`): the
runner's queues and bookkeeping, imports, library threads. Rows:

decode (the source's frames, pixels included), proxy (the grey analysis picture), detection
and matching (the feature backend), clustering, fit (the motion model, without its
clustering), smoothing, warp (the compensator), fill, encode (the sink).

Run: ``python bench/breakdown.py CLIP [PIPELINE[:key=value,...] ...] [--repeat 3]``; each
figure is the median of the repeats.
"""

from __future__ import annotations

import argparse
import contextlib
import resource
import statistics
import sys
import tempfile
import threading
import time
from collections import defaultdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from stabflow.engine.chain import Chain  # noqa: E402

from bench.analysis_speed import pipeline_from_spec  # noqa: E402

ROWS = ("decode", "proxy", "detection", "matching", "clustering", "fit", "smoothing", "warp",
        "fill", "encode", "other")
#: Each stage kind's per-frame methods, and the row they count in.
METHODS = {
    "features": {"detect": "detection", "match": "matching", "reward": "matching"},
    "clusterer": {"cluster": "clustering", "consensus": "clustering"},
    "motion": {"estimate": "fit"},
    "smoother": {"push": "smoothing", "finish": "smoothing"},
    "compensator": {"observe": "warp", "plan": "warp", "correction": "warp",
                    "compensate": "warp"},
    "fill": {"fill": "fill", "hold": "fill"},
}


class Clock:
    """CPU seconds per row, each call's own (its inner calls' time goes to their rows)."""

    def __init__(self):
        self.seconds: dict[str, float] = defaultdict(float)
        self._lock = threading.Lock()
        self._local = threading.local()

    @contextlib.contextmanager
    def timing(self, row: str):
        stack = self._local.__dict__.setdefault("stack", [])
        stack.append(0.0)  # time of the calls inside this one
        started = time.thread_time()
        try:
            yield
        finally:
            spent = time.thread_time() - started
            inner = stack.pop()
            if stack:
                stack[-1] += spent
            with self._lock:
                self.seconds[row] += spent - inner

    def wrap(self, function, row: str):
        def timed(*args, **kwargs):
            with self.timing(row):
                return function(*args, **kwargs)
        return timed

    def wrap_iterator(self, iterator, row: str):
        iterator = iter(iterator)
        while True:
            with self.timing(row):
                try:
                    item = next(iterator)
                except StopIteration:
                    return
            yield item


@contextlib.contextmanager
def instrumented(pipeline, clock: Clock):
    """The classes of ``pipeline``'s stages (and the chain's proxy) timed by ``clock`` while
    the block runs; restored after it."""
    saved = []

    def patch(owner, name, replacement):
        saved.append((owner, name, owner.__dict__.get(name)))
        setattr(owner, name, replacement)

    for kind, methods in METHODS.items():
        if kind not in pipeline.config.stages:
            continue
        cls = type(pipeline.build(kind))
        for name, row in methods.items():
            if hasattr(cls, name):
                patch(cls, name, clock.wrap(getattr(cls, name), row))
    patch(Chain, "proxy", clock.wrap(Chain.proxy, "proxy"))
    source, sink = type(pipeline.build("source")), type(pipeline.build("sink"))
    source_open, sink_open = source.open, sink.open

    def timed_source(self, *args, **kwargs):
        reader = source_open(self, *args, **kwargs)
        reader_cls = type(reader)
        if "__iter__" not in reader_cls.__dict__ or getattr(reader_cls, "_timed", False):
            return reader
        iterate = reader_cls.__iter__
        patch(reader_cls, "__iter__", lambda r: clock.wrap_iterator(iterate(r), "decode"))
        patch(reader_cls, "_timed", True)
        return reader

    def timed_sink(self, *args, **kwargs):
        writer = sink_open(self, *args, **kwargs)
        writer_cls = type(writer)
        if not getattr(writer_cls, "_timed", False):
            for name in ("write", "passthrough", "close"):
                if hasattr(writer_cls, name):
                    patch(writer_cls, name, clock.wrap(getattr(writer_cls, name), "encode"))
            patch(writer_cls, "_timed", True)
        return writer

    patch(source, "open", timed_source)
    patch(sink, "open", timed_sink)
    try:
        yield
    finally:
        for owner, name, original in reversed(saved):
            if original is None:
                delattr(owner, name)
            else:
                setattr(owner, name, original)


def cpu_seconds() -> float:
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def breakdown(spec: str, clip: Path) -> tuple[dict[str, float], float, int]:
    """One run of ``spec`` on ``clip``: CPU seconds per row, the wall time, the frames."""
    pipeline = pipeline_from_spec(spec + ("," if ":" in spec else ":")
                                  + "source.threads=1,sink.threads=1")
    clock = Clock()
    with tempfile.TemporaryDirectory() as scratch, instrumented(pipeline, clock):
        cpu, wall = cpu_seconds(), time.perf_counter()
        summary = pipeline.run(clip, Path(scratch) / "out.mkv")
        wall, cpu = time.perf_counter() - wall, cpu_seconds() - cpu
    rows = {row: clock.seconds.get(row, 0.0) for row in ROWS[:-1]}
    rows["other"] = max(cpu - sum(rows.values()), 0.0)
    return rows, wall, summary.frames


def table(clip: Path, pipelines: list[str], repeat: int = 3) -> str:
    """The breakdown of each pipeline on ``clip`` as a Markdown table (medians of
    ``repeat`` runs in this process: imports are done by the first, so they are not in it)."""
    results = {}
    for spec in pipelines:
        runs = [breakdown(spec, clip) for _ in range(repeat)]
        rows = {row: statistics.median(run[0][row] for run in runs) for row in ROWS}
        results[spec] = (rows, statistics.median(run[1] for run in runs), runs[0][2])
    lines = [f"{clip.name}: CPU seconds per stage, median of {repeat} (decoder and encoder on "
             "one thread each)", "", "| row | " + " | ".join(pipelines) + " |",
             "|---" * (len(pipelines) + 1) + "|"]
    for row in ROWS + ("total", "wall"):
        cells = []
        for rows, wall, frames in results.values():
            total = sum(rows.values())
            value = {"total": total, "wall": wall}.get(row, rows.get(row))
            share = f" ({100 * value / total:.0f} %)" if row in rows else ""
            per_frame = f", {1000 * value / frames:.1f} ms/frame" if row != "wall" else ""
            cells.append(f"{value:.2f} s{share}{per_frame}")
        lines.append(f"| {row} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("clip", type=Path)
    parser.add_argument("pipelines", nargs="*", default=["default"])
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args(argv)
    print(table(args.clip, args.pipelines, args.repeat))


if __name__ == "__main__":
    main()
