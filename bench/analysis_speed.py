"""Analysis alone: frames per second of the motion measurement, without decoding, smoothing,
warping or encoding (issue 9's "analysis alone" target is in these units).

Every frame of a clip is decoded first (the product's own source stage); then each pipeline's
analysis stages run over them through the public per-frame step (``Analysis.detect`` and
``Analysis.step``, as the runner calls them, the proxy built from each decoded picture as the
runner builds it). Prints the median of ``--repeat`` runs per pipeline, and each one's ratio to
the first pipeline given.

With ``--threads 1,2``: detection alone (the feature backend's ``detect`` on proxies made
beforehand) through the runner's detect pump (:class:`stabflow.engine.pump.Pump`, ``workers``
threads, frames in order), at each number of threads, taking turns, and its ratio to the first
number in each round (issue 24's target: two threads at least 1.8 times one).

Usage: ``python bench/analysis_speed.py CLIP [--repeat 3] [--frames 300] [--threads 1,2]
PIPELINE[:key=value,...] ...`` where PIPELINE is a preset name (``default``, ``fast``, ...) or a
YAML file.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from stabflow import Chain, Pipeline  # noqa: E402
from stabflow.config import preset_path  # noqa: E402
from stabflow.engine.pump import Pump, Queue  # noqa: E402
from stabflow.engine.threads import one_thread_per_library_call  # noqa: E402


def decoded(pipeline: Pipeline, clip: Path, limit: int):
    """The clip's first ``limit`` frames and its video stream, decoded by the source stage."""
    source = pipeline.build("source")
    reader = source.open(clip, video_only=True)
    frames = []
    for item in reader:
        if hasattr(item, "picture"):
            frames.append(item)
            if len(frames) >= limit:
                break
    video = reader.streams.video
    reader.close()
    return frames, video


def started_chain(pipeline: Pipeline, video) -> Chain:
    """Fresh stages of ``pipeline``, started for the stream as a run starts them."""
    chain = Chain.from_pipeline(pipeline)
    chain.start(video)
    return chain


def analysis_seconds(pipeline: Pipeline, frames, video) -> float:
    """Wall time of one pass of the pipeline's analysis over ``frames`` (proxy, detection,
    the analysis step), as a run's first pass does them."""
    chain = started_chain(pipeline, video)
    started = time.perf_counter()
    for frame in frames:
        proxy = chain.proxy(frame)
        chain.step(proxy, chain.analysis.detect(proxy))
    return time.perf_counter() - started


def detection_seconds(pipeline: Pipeline, frames, video, threads: int) -> float:
    """Wall time of the feature backend's ``detect`` over ``frames``' proxies (made first) on
    ``threads`` threads of the runner's detect pump, the libraries at one thread each as in a
    run."""
    chain = started_chain(pipeline, video)
    proxies = {frame.index: chain.proxy(frame) for frame in frames}
    detect = chain.analysis.detect
    with one_thread_per_library_call():
        started = time.perf_counter()
        for _ in Pump(frames, Queue(8, 1 << 40), "detect", lambda f: detect(proxies[f.index]),
                      workers=threads):
            pass
        return time.perf_counter() - started


def detection_rates(pipeline: Pipeline, frames, video, counts: list[int], repeat: int
                    ) -> tuple[dict[int, float], dict[int, float]]:
    """Detection alone at each of ``counts`` threads, the counts taking turns ``repeat`` times
    (so a slow spell of the machine weighs on all of them): the median rate of each (frames
    per second) and the median over rounds of its rate over the first count's."""
    seconds = {threads: [] for threads in counts}
    for _ in range(repeat):
        for threads in counts:
            seconds[threads].append(detection_seconds(pipeline, frames, video, threads))
    rates = {threads: len(frames) / statistics.median(seconds[threads]) for threads in counts}
    ratios = {threads: statistics.median(base / each for base, each in
                                         zip(seconds[counts[0]], seconds[threads]))
              for threads in counts}
    return rates, ratios


def pipeline_from_spec(spec: str) -> Pipeline:
    """``spec``: a preset name or YAML file, then ``:key=value,...`` overrides."""
    name, _, settings = spec.partition(":")
    path = Path(name) if name.endswith((".yaml", ".yml")) else preset_path(name)
    return Pipeline.from_yaml(path, overrides=[s for s in settings.split(",") if s])


def analysis_fps(spec: str, clip: Path, repeat: int = 3, limit: int = 300
                 ) -> tuple[float, int, object]:
    """``spec`` (a preset name or YAML file, then ``:key=value,...``) over ``clip``'s first
    ``limit`` frames: (frames per second, median of ``repeat`` passes; frames; the stream)."""
    pipeline = pipeline_from_spec(spec)
    frames, video = decoded(pipeline, clip, limit)
    seconds = statistics.median(analysis_seconds(pipeline, frames, video)
                                for _ in range(repeat))
    return len(frames) / seconds, len(frames), video


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("clip", type=Path)
    parser.add_argument("pipelines", nargs="+")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--frames", type=int, default=300)
    parser.add_argument("--threads", default=None,
                        help="comma-separated thread counts: detection alone at each")
    args = parser.parse_args(argv)
    if args.threads:
        counts = [int(t) for t in args.threads.split(",")]
        for spec in args.pipelines:
            pipeline = pipeline_from_spec(spec)
            frames, video = decoded(pipeline, args.clip, args.frames)
            rates, ratios = detection_rates(pipeline, frames, video, counts, args.repeat)
            for threads in counts:
                print(f"{spec:40s} {video.width}x{video.height} {len(frames)} frames: detection "
                      f"on {threads} thread(s) {rates[threads]:7.1f} fps (median of "
                      f"{args.repeat}), {ratios[threads]:.2f}x {counts[0]} thread(s), paired")
        return
    base = None
    for spec in args.pipelines:
        fps, count, video = analysis_fps(spec, args.clip, args.repeat, args.frames)
        base = base or fps
        print(f"{spec:60s} {video.width}x{video.height} {count} frames: analysis "
              f"{fps:7.1f} fps (median of {args.repeat}), {fps / base:.2f}x the first")


if __name__ == "__main__":
    main()
