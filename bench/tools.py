"""The tools under test, each run as a child process so wall time and peak memory are its own.

Every encode uses the same settings (:data:`X264`): libx264, preset medium, crf 18, yuv420p,
audio copied. The baseline for every end-to-end ratio is :func:`plain_transcode`, ffmpeg
re-encoding the clip with exactly those settings.
"""

from __future__ import annotations

import json
import shlex
import shutil
import statistics
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from bench.metrics import read_vidstab_motions

HERE = Path(__file__).resolve().parent
PIPELINES = HERE.parent / "stabflow" / "pipelines"
X264 = ["-c:v", "libx264", "-preset", "medium", "-crf", "18", "-pix_fmt", "yuv420p"]
STABFLOW_SINK = ["sink.codec=libx264", "sink.preset=medium", "sink.crf=18", "sink.pix_fmt=yuv420p"]


@dataclass
class Process:
    """One finished child process: wall seconds and peak resident memory (MiB)."""

    command: list[str]
    seconds: float
    peak_mib: float


@dataclass
class ToolRun:
    """A tool's run on one clip: wall time and peak memory of its processes (or, combined over
    rounds by :func:`combined`, the median time and the largest peak)."""

    output: Path
    seconds: float  # end to end, all its processes
    analysis_seconds: float | None  # the motion-analysis part, where the tool tells it apart
    peak_mib: float  # the largest peak of any of its processes
    commands: list[str]
    path: np.ndarray | None = field(default=None, repr=False)  # its camera-path estimate
    extra: dict = field(default_factory=dict)


def combined(runs: list[ToolRun]) -> ToolRun:
    """One tool's rounds as one run: median seconds (and analysis seconds), the largest peak,
    the last round's output, path and details."""
    last = runs[-1]
    analysis = [run.analysis_seconds for run in runs if run.analysis_seconds is not None]
    return ToolRun(last.output, statistics.median(run.seconds for run in runs),
                   statistics.median(analysis) if analysis else None,
                   max(run.peak_mib for run in runs), last.commands, last.path, last.extra)


def paired_ratio(runs: list[ToolRun], baselines: list[ToolRun]) -> float:
    """The median over rounds of a tool's time over the baseline's in the same round: each
    round runs the baseline and every tool back to back, so a slow spell of the machine
    weighs on both sides of a ratio."""
    return statistics.median(run.seconds / base.seconds for run, base in zip(runs, baselines))


def git_revision() -> str | None:
    """The commit the working tree is at, ``-dirty`` if it has uncommitted changes."""
    try:
        return subprocess.run(["git", "describe", "--always", "--dirty"], capture_output=True,
                              text=True, cwd=HERE.parent, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return None


def compile_product() -> None:
    """Compile stabflow's own modules to bytecode beside them, as installing a package does:
    where ``PYTHONDONTWRITEBYTECODE`` is set, an editable checkout would otherwise compile them
    again in every timed run (third-party packages have their ``.pyc`` from pip)."""
    import compileall

    import stabflow
    import stabflow_plugins

    for package in (stabflow, stabflow_plugins):
        compileall.compile_dir(Path(package.__file__).resolve().parent, quiet=1)


def run_process(command: list[str], cwd: Path, log: Path) -> Process:
    """Run ``command`` to completion under ``peak_rss.py``, which times it and reads its own
    max RSS (``wait4`` here would report this process's memory: see that launcher)."""
    measured = cwd / ".process.json"
    with open(log, "ab") as sink:
        sink.write(("$ " + shlex.join(command) + "\n").encode())
        sink.flush()
        code = subprocess.call([sys.executable, "-S", str(HERE / "peak_rss.py"), str(measured),
                                *command], cwd=cwd, stdout=sink, stderr=sink)
    if code != 0:
        raise RuntimeError(f"failed ({code}): {shlex.join(command)}; see {log}")
    figures = json.loads(measured.read_text())
    measured.unlink()
    return Process(command, figures["seconds"], figures["peak_kib"] / 1024.0)


def total(processes: list[Process]) -> tuple[float, float]:
    """Wall seconds of processes run one after another, and the largest peak (MiB)."""
    return sum(p.seconds for p in processes), max(p.peak_mib for p in processes)


def plain_transcode(source: Path, work: Path) -> ToolRun:
    """The baseline: decode and re-encode with the shared settings, nothing else (through PyAV,
    ``bench/pyav_transcode.py``, where no ``ffmpeg`` is on the PATH)."""
    output = work / "plain.mp4"
    command = ["ffmpeg", "-v", "error", "-y", "-i", str(source), *X264, "-c:a", "copy",
               str(output)]
    if shutil.which("ffmpeg") is None:
        command = [sys.executable, str(HERE / "pyav_transcode.py"), str(source), str(output)]
    seconds, peak = total([run_process(command, work, work / "log.txt")])
    return ToolRun(output, seconds, None, peak, [shlex.join(command)])


#: The vid.stab variants compared against: its defaults, stronger smoothing, and a still camera
#: (tripod=1 holds frame 1; detect and transform both take it).
VIDSTAB_VARIANTS = {"vid.stab": "", "vid.stab smoothing=30": "smoothing=30",
                    "vid.stab tripod=1": "tripod=1"}


def vidstab(source: Path, work: Path, variant: str = "vid.stab") -> ToolRun:
    """ffmpeg vid.stab: vidstabdetect, then vidstabtransform (``debug=1`` makes it write
    ``global_motions.trf``, its per-frame global motion, in the cwd), with the options of
    ``VIDSTAB_VARIANTS[variant]``."""
    options = VIDSTAB_VARIANTS[variant]
    stem = "vidstab" + (f"_{options.replace('=', '')}" if options else "")
    output = work / f"{stem}.mp4"
    detect_options = ":tripod=1" if "tripod" in options else ""
    transform_options = f":{options}" if options else ""
    detect = ["ffmpeg", "-v", "error", "-y", "-i", str(source), "-vf",
              f"vidstabdetect=result=transforms.trf{detect_options}", "-f", "null", "-"]
    transform = ["ffmpeg", "-v", "error", "-y", "-i", str(source), "-vf",
                 f"vidstabtransform=input=transforms.trf:debug=1{transform_options}", *X264,
                 "-c:a", "copy", str(output)]
    log = work / "log.txt"
    processes = [run_process(detect, work, log), run_process(transform, work, log)]
    seconds, peak = total(processes)
    return ToolRun(output, seconds, processes[0].seconds, peak,
                   [shlex.join(detect), shlex.join(transform)],
                   read_vidstab_motions(work / "global_motions.trf"))


def stabflow(pipeline: str, source: Path, work: Path, overrides: tuple[str, ...] = (),
             name: str | None = None) -> ToolRun:
    """A stabflow pipeline (``stabflow/pipelines/<pipeline>.yaml``, or a YAML file's path)
    through ``bench/stabflow_job.py``, with ``overrides`` (``--set`` settings) after the
    bench's sink settings; ``name`` (default: the pipeline's) names its output files."""
    yaml = Path(pipeline).resolve() if pipeline.endswith((".yaml", ".yml")) else \
        PIPELINES / f"{pipeline}.yaml"  # absolute: the job runs in ``work``
    name = name or yaml.stem
    output = work / f"stabflow_{name}.mp4"
    result = work / f"stabflow_{name}.json"
    settings = [*STABFLOW_SINK, *overrides]
    command = [sys.executable, str(HERE / "stabflow_job.py"), str(yaml), str(source),
               str(output), str(result), *settings]
    seconds, peak = total([run_process(command, work, work / "log.txt")])
    summary = json.loads(result.read_text())
    analysis = summary["frames"] / summary["analysis_fps"] if summary["analysis_fps"] else None
    shown = yaml.relative_to(HERE.parent) if yaml.is_relative_to(HERE.parent) else yaml
    cli = shlex.join(["stabflow", "run", str(shown), "-i", str(source),
                      "-o", str(output), "--overwrite",
                      *[part for s in settings for part in ("--set", s)]])
    return ToolRun(output, seconds, analysis, peak, [cli],
                   np.array(summary["path"]) if summary.get("path") else None,
                   {"summary": {k: v for k, v in summary.items() if k not in ("path", "desired")}})


def vidstab_available() -> bool:
    """Whether ``ffmpeg`` is on PATH and was built with libvidstab."""
    try:
        filters = subprocess.run(["ffmpeg", "-hide_banner", "-filters"], capture_output=True,
                                 text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        return False
    return "vidstabdetect" in filters and "vidstabtransform" in filters
