"""Benchmark: stabflow against ffmpeg's vid.stab on real and generated clips; prints a table.

Not part of the tests. For every clip it measures ITF (input and output), residual jitter,
ground-truth motion error where the truth is known, analysis and end-to-end speed, peak memory,
and end-to-end time relative to a plain ffmpeg transcode with the same encoder settings, then
checks the issue's targets. Results also go to ``<out>/results.json``; a full run (every clip:
no ``--only``, no ``--quick``, the real clips present) also writes the report to
``docs/benchmarks.md``, which the README's benchmark summary points to.

On generated clips it also measures the fill of the output's border against the clean scene
(band PSNR, :mod:`bench.fill`) and, with ``--sheets DIR``, writes PNG contact sheets of each
output's worst-filled frames there.

Run: ``.venv/bin/python bench/run.py [--clips DIR] [--quick] [--only NAME] [--repeat N]
[--out bench-out] [--sheets DIR]`` (``make bench`` installs ffmpeg with vid.stab first).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shlex
import subprocess
import sys
import time
from dataclasses import asdict
from datetime import datetime, timezone
from functools import partial
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # `bench` as a package

from bench import clips as clip_sources  # noqa: E402
from bench import analysis_speed, fill, metrics, report, tools  # noqa: E402
from bench.clips import BenchClip  # noqa: E402
from bench.report import Row  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs" / "benchmarks.md"
STARTED = time.perf_counter()


def parse_args(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--clips", type=Path, default=ROOT.parent / "shared" / "clips",
                        help="folder of real clips (default: ../shared/clips; skipped if absent)")
    parser.add_argument("--quick", action="store_true",
                        help="generated clips only, short (60 and 240 frames)")
    parser.add_argument("--only", action="append", default=[], metavar="NAME",
                        help="only the clip(s) with this name (file stem); repeatable, or "
                             "comma-separated")
    parser.add_argument("--repeat", type=int, default=1,
                        help="timed runs per tool and clip; times are medians (default 1)")
    parser.add_argument("--out", type=Path, default=ROOT / "bench-out",
                        help="where outputs, logs and results.json go (default bench-out)")
    parser.add_argument("--sheets", type=Path, default=None, metavar="DIR",
                        help="write PNG contact sheets of each output's worst-filled frames "
                             "(lowest band PSNR; generated clips) to DIR/<clip>/<tool>.png "
                             "(e.g. bench-out/sheets, outside git)")
    parser.add_argument("--sheet-frames", type=int, default=4, metavar="N",
                        help="frames per contact sheet (default 4)")
    parser.add_argument("--fill-every", type=int, default=None, metavar="N",
                        help="band PSNR on every N-th frame (default 1; 2 with --quick)")
    args = parser.parse_args(argv)
    if args.fill_every is None:
        args.fill_every = 2 if args.quick else 1
    if args.fill_every < 1:
        parser.error("--fill-every must be at least 1")
    args.only = {name for item in args.only for name in item.split(",") if name}
    args.out = args.out.resolve()  # the tools run with their work folder as cwd
    args.sheets = args.sheets.resolve() if args.sheets else None
    if args.repeat < 1:
        parser.error("--repeat must be at least 1")
    return args


def log(text: str) -> None:
    """Progress on stderr, so stdout holds only the report."""
    print(f"[{time.perf_counter() - STARTED:7.1f} s] {text}", file=sys.stderr, flush=True)


def collect_clips(args) -> list[BenchClip]:
    """Real clips (unless --quick), then the generated ones (written under <out>/clips); a
    1080p clip is generated only when no real one exists, for the speed target."""
    available = [] if args.quick else clip_sources.real_clips(args.clips)
    if not args.quick and not args.clips.is_dir():
        log(f"no real clips: {args.clips} is absent, skipped")
    real = [clip for clip in available if not args.only or clip.name in args.only]
    need_1080p = not args.quick and not any(clip.height >= 1080 for clip in available)
    folder = args.out / "clips"
    folder.mkdir(parents=True, exist_ok=True)
    generated = []
    for spec in clip_sources.generated_specs(args.quick, need_1080p):
        if args.only and spec.name not in args.only:
            continue
        key = clip_sources.cache_key(spec)
        log(f"generating {spec.name} ({spec.width}x{spec.height}, {spec.total_frames} frames)")
        clip = clip_sources.generate(spec, folder / key)
        generated.append(clip)
    unknown = args.only - {clip.name for clip in real + generated}
    if unknown:
        log(f"--only: no clip named {', '.join(sorted(unknown))}")
    return real + generated


def bench_clip(clip: BenchClip, args, have_vidstab: bool) -> list[Row]:
    """Every tool on one clip, one after another (never two timed runs at once)."""
    work = args.out / "work" / clip.name
    work.mkdir(parents=True, exist_ok=True)
    (work / "log.txt").unlink(missing_ok=True)
    log(f"{clip.name}: measuring input")
    source = metrics.measure_video(clip.path)
    tools_here = {report.TRANSCODE: lambda: tools.plain_transcode(clip.path, work)}
    for pipeline in clip_sources.stabflow_pipelines(clip):
        tools_here[f"stabflow {pipeline}"] = partial(tools.stabflow, pipeline, clip.path, work)
    if have_vidstab:
        for variant in clip_sources.vidstab_variants(clip):
            tools_here[variant] = partial(tools.vidstab, clip.path, work, variant)
    # Paired rounds: every round runs the transcode and each tool back to back, and a tool's
    # ratio to the transcode is the median of its rounds' ratios.
    rounds = {tool: [] for tool in tools_here}
    for round_index in range(args.repeat):
        for tool, call in tools_here.items():
            log(f"{clip.name}: {tool} (round {round_index + 1} of {args.repeat})")
            rounds[tool].append(call())
    baselines = rounds.pop(report.TRANSCODE)
    plain = tools.combined(baselines)
    rows = [transcode_row(clip, source, plain, args.fill_every)]
    for tool, runs in rounds.items():
        log(f"{clip.name}: measuring {tool} output")
        rows.append(tool_row(clip, tool, tools.combined(runs), source,
                             tools.paired_ratio(runs, baselines), sheets=args.sheets,
                             sheet_frames=args.sheet_frames, fill_every=args.fill_every))
        if tool == "stabflow fast" and (clip.width, clip.height) == (640, 360):
            log(f"{clip.name}: fast analysis alone")  # issue 9's target is in these units
            rows[-1].analysis_alone_fps = analysis_speed.analysis_fps("fast", clip.path)[0]
    return rows


def transcode_row(clip: BenchClip, source: metrics.VideoMeasure, plain: tools.ToolRun,
                  every: int = 1) -> Row:
    """The input's own figures, the plain transcode's cost, and (generated clips) the neutral
    estimator's error on the input: the floor under every measured output figure."""
    row = Row(clip.name, report.TRANSCODE, source.frames, f"{clip.width}x{clip.height}",
              followed_subject=clip.role == clip_sources.FOLLOWED,
              itf_in=source.itf, itf_crop_in=source.itf_crop,
              jitter_in_px=metrics.jitter(source.centre_path, clip.fps)[0],
              e2e_fps=source.frames / plain.seconds, e2e_seconds=plain.seconds,
              vs_transcode=1.0, peak_mib=plain.peak_mib, identical_pairs=source.identical_pairs,
              lost_pairs=source.lost, commands=plain.commands)
    if clip.true_poses is not None:
        row.gt_path_px, row.gt_path_deg = metrics.path_error(source.path, clip.true_poses)
        row.gt_step_px = metrics.step_error(source.path, clip.true_poses)
    if clip.clean is not None:
        row.background_px = metrics.background_residual(clip.path, clip.clean,
                                                        clip.object_boxes, clip.fps)
    add_fill(row, clip, clip.path, every=every)
    return row


def add_fill(row: Row, clip: BenchClip, video: Path, sheets: Path | None = None,
             sheet_frames: int = 4, every: int = 1) -> fill.FillMeasure | None:
    """Band and centre PSNR against the clean scene (generated clips, :mod:`bench.fill`, on
    every ``every``-th frame) into ``row``, and with ``sheets`` a contact sheet of the worst
    frames in ``sheets/<clip>/<tool>.png``."""
    if clip.truth is None:
        return None
    measure = fill.measure_fill(video, clip.truth, every)
    row.band_db, row.centre_db = measure.band_db, measure.centre_db
    row.band_gap_db, row.band_worse = measure.gap_db, measure.worse_share
    row.band_lost, row.uncovered_db = measure.lost, measure.uncovered_db
    if sheets is not None:
        name = row.tool.replace(" ", "_").replace("=", "")
        written = fill.contact_sheet(
            clip.path, video, clip.truth, measure, sheets / clip.name / f"{name}.png",
            f"{clip.name}, {row.tool}: the {sheet_frames} frames with the lowest band PSNR "
            f"(mean gap {report._f(measure.gap_db, signed=True)} dB)", sheet_frames)
        if written:
            log(f"{clip.name}: wrote {written}")
    return measure


def summary_value(summary, name: str):
    """A field of a run summary, a RunSummary or its JSON (None where it has no such field:
    ``filled`` is newer than some summaries)."""
    return summary.get(name) if isinstance(summary, dict) else getattr(summary, name, None)


def mean_max(value) -> tuple[float | None, float | None]:
    """(mean, max) of a summary's {mean, max} figure (a dict, or a record with those fields)."""
    if value is None:
        return None, None
    if isinstance(value, dict):
        return value.get("mean"), value.get("max")
    return getattr(value, "mean", None), getattr(value, "max", None)


def tool_row(clip: BenchClip, tool: str, run: tools.ToolRun, source: metrics.VideoMeasure,
             vs_transcode: float, sheets: Path | None = None, sheet_frames: int = 4,
             fill_every: int = 1) -> Row:
    output = metrics.measure_video(run.output)
    jitter_px, jitter_deg = metrics.jitter(output.centre_path, clip.fps)
    row = Row(clip.name, tool, output.frames, f"{clip.width}x{clip.height}",
              followed_subject=clip.role == clip_sources.FOLLOWED,
              itf_in=source.itf, itf_out=output.itf, itf_crop_in=source.itf_crop,
              itf_crop_out=output.itf_crop,
              jitter_in_px=metrics.jitter(source.centre_path, clip.fps)[0],
              jitter_out_px=jitter_px, jitter_out_deg=jitter_deg,
              analysis_fps=source.frames / run.analysis_seconds if run.analysis_seconds else None,
              e2e_fps=source.frames / run.seconds, e2e_seconds=run.seconds,
              vs_transcode=vs_transcode, peak_mib=run.peak_mib,
              identical_pairs=output.identical_pairs, lost_pairs=output.lost,
              commands=run.commands)
    summary = run.extra.get("summary", {})
    if tool.startswith("stabflow") and summary.get("analysis_fps"):
        row.analysis_fps = summary["analysis_fps"]
    if summary.get("border"):
        row.border_own_max = summary["border"]["max"]
    if tool.startswith("stabflow"):
        row.filled_mean, row.filled_max = mean_max(summary_value(summary, "filled"))
    framing = metrics.framing(clip.path, run.output)
    if framing is not None:
        row.border_mean, row.border_max = framing.border_mean, framing.border_max
        row.fov_mean, row.fov_min = framing.fov_mean, framing.fov_min
    if clip.true_poses is not None:
        error = metrics.path_error(run.path, clip.true_poses)
        if error is not None:
            row.gt_path_px, row.gt_path_deg = error
        row.gt_step_px = metrics.step_error(run.path, clip.true_poses)
        if clip.intended in ("still", "pan"):
            row.residual_px, row.residual_deg = metrics.residual_motion(output.centre_path,
                                                                        clip.intended)
    if clip.clean is not None:
        row.background_px = metrics.background_residual(run.output, clip.clean,
                                                        clip.object_boxes, clip.fps)
    add_fill(row, clip, run.output, sheets, sheet_frames, fill_every)
    return row


def environment() -> dict:
    """What the figures depend on: machine, ffmpeg, stabflow version and revision (the revision
    goes to results.json only)."""
    def first_line(command):
        try:
            return subprocess.run(command, capture_output=True, text=True, cwd=ROOT,
                                  check=True).stdout.splitlines()[0]
        except (OSError, subprocess.CalledProcessError, IndexError):
            return None
    import stabflow
    return {"cpus": os.cpu_count(), "cpu": cpu_model(), "machine": platform.machine(),
            "system": f"{platform.system()} {platform.release()}",
            "python": platform.python_version(), "stabflow": stabflow.__version__,
            "git": first_line(["git", "describe", "--always", "--dirty"]),
            "ffmpeg": first_line(["ffmpeg", "-hide_banner", "-version"])}


def cpu_model() -> str | None:
    """The processor's name from /proc/cpuinfo (Linux), else what platform says."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or None


def full_run(args, clips: list[BenchClip]) -> bool:
    """Every clip ran: the report may stand for the project in docs/benchmarks.md."""
    return not args.only and not args.quick and any(clip.role == "real" for clip in clips)


def write_docs(text: str, path: Path = DOCS) -> None:
    """Replace ``path`` with ``text`` whole (a temporary file renamed), never half-written."""
    partial = path.with_name(f".{path.name}.partial")
    partial.write_text(text)
    partial.replace(path)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(sys.argv[1:] if argv is None else argv)
    command = shlex.join([".venv/bin/python", "bench/run.py", *(sys.argv[1:] if argv is None
                                                                else argv)])
    tools.compile_product()
    have_vidstab = tools.vidstab_available()
    if not have_vidstab:
        log("ffmpeg with vid.stab not found (make bench installs it): vid.stab rows skipped")
    args.out.mkdir(parents=True, exist_ok=True)
    rows: list[Row] = []
    clips = collect_clips(args)
    for clip in clips:
        rows.extend(bench_clip(clip, args, have_vidstab))
    verdict_items = report.verdicts(rows)
    seconds = time.perf_counter() - STARTED
    env = environment()
    text = report.document(rows, verdict_items, command=command, seconds=seconds, env=env,
                           date=datetime.now(timezone.utc).strftime("%Y-%m-%d"))
    print(text)
    results = {"command": command, "wall_seconds": seconds, "environment": env,
               "rows": [dict(asdict(row), itf_gain=row.itf_gain,
                             itf_crop_gain=row.itf_crop_gain) for row in rows],
               "verdicts": verdict_items}
    (args.out / "results.json").write_text(json.dumps(results, indent=2))
    log(f"wrote {args.out / 'results.json'}")
    if full_run(args, clips):
        write_docs(text)
        log(f"wrote {DOCS}")
    else:
        log(f"not every clip ran (--only, --quick or no real clips): {DOCS} left as it is")
    return 0


if __name__ == "__main__":
    sys.exit(main())
