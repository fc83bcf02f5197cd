"""Speed against a plain transcode, paired: each round runs the transcode and then every
pipeline on the clip back to back (the processes and encoder settings ``bench/run.py`` uses:
:func:`bench.tools.plain_transcode`, :func:`bench.tools.stabflow`), and a pipeline's figure is
the median over rounds of its wall time over the transcode's in the same round, so a slow
spell of the machine weighs on both sides. Also the kept picture (mean and least field of
view, from the run's summary) and the peak memory above the transcode's.

Then, with ``--out``, detection alone on one thread and two (``bench/analysis_speed.py``) and
the per-stage CPU breakdown (``bench/breakdown.py``) of each clip, all written to that file.

Run: ``python bench/speed.py [CLIP ...] [--pipelines default,fast] [--rounds 3] [--out
docs/speed.md]`` (default clips: the shared park_walk and dog_lawn_1080p).
"""

from __future__ import annotations

import argparse
import os
import shlex
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench import tools  # noqa: E402
from bench.analysis_speed import decoded, detection_rates, pipeline_from_spec  # noqa: E402
from bench.breakdown import table  # noqa: E402

CLIPS = Path(__file__).resolve().parents[2] / "shared" / "clips"
DEFAULT_CLIPS = [CLIPS / "park_walk.mp4", CLIPS / "dog_lawn_1080p.mp4"]


def rounds(clip: Path, pipelines: list[str], count: int) -> dict[str, list[tools.ToolRun]]:
    runs: dict[str, list[tools.ToolRun]] = {"transcode": []}
    for _ in range(count):
        with tempfile.TemporaryDirectory() as scratch:
            work = Path(scratch)
            runs["transcode"].append(tools.plain_transcode(clip, work))
            for spec in pipelines:
                name, _, settings = spec.partition(":")
                overrides = tuple(s for s in settings.split(",") if s)
                runs.setdefault(spec, []).append(tools.stabflow(name, clip, work, overrides))
    return runs


def paired_table(clips: list[Path], pipelines: list[str], count: int) -> list[str]:
    lines = [f"| clip | pipeline | × transcode (median of {count}, paired) | wall s | "
             "transcode s | FOV mean / min | peak MiB above the transcode's |",
             "|---|---|---|---|---|---|---|"]
    for clip in clips:
        runs = rounds(clip.resolve(), pipelines, count)
        base = runs["transcode"]
        for spec in pipelines:
            summary = runs[spec][-1].extra["summary"]
            crop = summary.get("crop") or {}
            # The zoom cuts `crop` of each dimension: the picture kept is (1 - crop)².
            fov = (f"{(1 - crop['mean']) ** 2:.3f} / {(1 - crop['max']) ** 2:.3f}"
                   if crop.get("mean") is not None else "—")
            lines.append(
                f"| {clip.stem} | {spec} | {tools.paired_ratio(runs[spec], base):.2f} | "
                f"{statistics.median(r.seconds for r in runs[spec]):.2f} | "
                f"{statistics.median(r.seconds for r in base):.2f} | {fov} | "
                f"{max(r.peak_mib for r in runs[spec]) - max(r.peak_mib for r in base):+.0f} |")
            print(lines[-1], flush=True)
    return lines


def detection_lines(clip: Path, spec: str, repeat: int) -> list[str]:
    """Detection alone on one thread and on two, taking turns
    (:func:`bench.analysis_speed.detection_rates`)."""
    pipeline = pipeline_from_spec(spec)
    frames, video = decoded(pipeline, clip, 300)
    rates, ratios = detection_rates(pipeline, frames, video, [1, 2], max(repeat, 5))
    return [f"Detection alone ({spec}, {clip.name}, {len(frames)} frames, one and two threads "
            f"taking turns {max(repeat, 5)} times): {rates[1]:.1f} fps on one thread, "
            f"{rates[2]:.1f} on two: **{ratios[2]:.2f}×** (median of the paired ratios; "
            "target ≥ 1.8×)."]


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("clips", type=Path, nargs="*", default=DEFAULT_CLIPS)
    parser.add_argument("--pipelines", default="default,fast",
                        help="comma-separated presets (PRESET:key=value;... for settings)")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--out", type=Path, default=None,
                        help="also write the report, with the breakdown, here (docs/speed.md)")
    args = parser.parse_args(argv)
    clips = [clip for clip in args.clips if clip.exists()]
    if not clips:
        print(f"no clip to time ({', '.join(map(str, args.clips))} absent): skipped")
        return
    pipelines = [p.replace(";", ",") for p in args.pipelines.split(",")]
    lines = paired_table(clips, pipelines, args.rounds)
    if args.out is None:
        return
    report = [HEADER.format(command=shlex.join(["bench/speed.py", *sys.argv[1:]]),
                            date=time.strftime("%Y-%m-%d"), cpus=os.cpu_count()),
              *lines, "", *detection_lines(clips[0], pipelines[0], args.rounds), "",
              "## Where the time goes", "",
              "CPU seconds per stage (`bench/breakdown.py`): each stage's per-frame calls timed "
              "on the thread that makes them, the decoder and encoder on one thread each so "
              "their work is on those threads; `other` is the rest of the process's CPU time "
              "(the runner's threads and queues, library threads). Start-up, the imports "
              "included, is `bench/startup.py`'s.", ""]
    for clip in clips:
        report += [table(clip, pipelines, args.rounds), ""]
    args.out.write_text("\n".join(report))
    print(f"wrote {args.out}")


HEADER = """# Speed

stabflow against a plain transcode of the same clip (ffmpeg, libx264 medium, crf 18, audio
copied), paired round by round, and where its CPU time goes. Written by `make bench`
(`bench/speed.py`); edits by hand are lost at the next run.

Command: `{command}`  
Date: {date}; {cpus} CPUs

"""


if __name__ == "__main__":
    main()
