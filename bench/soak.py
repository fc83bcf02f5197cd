"""Soak benchmark: a long generated stream through the default pipeline; does memory stay flat?

A 160x120 h264 clip of ``--frames`` frames (default 100,000) of a textured scene under camera
shake is generated once into ``<out>/`` and reused, and so is a clip of its first 1,000 frames.
The default pipeline runs on each in a process of its own (a peak cannot be reset, and in a
two-pass run frame 1,000 of the first pass comes before the encoder exists). A subscriber to
the bus's ``Progress`` messages samples the process's memory at frame 1,000, every 10,000 frames,
at the last frame and once more after the run returns (the end): VmRSS (resident now) and VmHWM
(the peak so far) from ``/proc/self/status``. The target is the long run's end peak within 5 %
of the 1,000-frame run's. RSS is reported beside the peak: a leak shows as RSS that keeps
rising, a one-off spike as a peak above a flat RSS.

Run: ``.venv/bin/python bench/soak.py [--frames N] [--out bench-out/soak] [--json FILE]``.
Prints a table; exits 0 on PASS, 1 on FAIL. Linux only (``/proc``).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import shlex
import subprocess
import sys
import threading
import time
from dataclasses import asdict, dataclass
from fractions import Fraction
from pathlib import Path

import av

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))  # the working tree's stabflow, as bench/run.py sees it

import stabflow  # noqa: E402
from stabflow import bus as messages  # noqa: E402
from stabflow.records import RunSummary  # noqa: E402
from stabflow.synthetic import make_clip  # noqa: E402
from bench import tools  # noqa: E402

#: The generated input. The shake repeats every ``period`` frames, so the generator's memory
#: (make_clip precomputes poses and a background covering all of them) does not grow with the
#: clip, and every period is the same work for the pipeline: memory should be flat.
CLIP = {"width": 160, "height": 120, "fps": 30, "period": 1000, "shake_px": 4.0,
        "shake_deg": 1.0, "objects": 2, "seed": 7, "crf": 23, "preset": "veryfast"}
REFERENCE = 1000  # the frame whose peak the end is compared with
EVERY = 10000  # and memory is sampled every this many frames
TOLERANCE = 1.05  # end peak / reference peak must stay at or below this


def parse_args(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--frames", type=int, default=100_000,
                        help="length of the generated stream (default 100000)")
    parser.add_argument("--out", type=Path, default=ROOT / "bench-out" / "soak",
                        help="cache of the generated input, and the output (default "
                             "bench-out/soak)")
    parser.add_argument("--json", type=Path, metavar="FILE", help="also write the figures here")
    parser.add_argument("--container", choices=("mkv", "mp4"), default="mkv",
                        help="the output's container (default mkv: its muxer keeps an index "
                             "entry per keyframe; mp4's keeps one per frame until the end, as "
                             "in ffmpeg, which grows with any encoder's length)")
    args = parser.parse_args(argv)
    if args.frames < REFERENCE:
        parser.error(f"--frames must be at least {REFERENCE} (the reference point)")
    return args


def log(text: str) -> None:
    """Progress on stderr, so stdout holds only the report (or a child's JSON)."""
    print(f"[{time.strftime('%H:%M:%S')}] {text}", file=sys.stderr, flush=True)


# -- the input -----------------------------------------------------------------------------


def input_path(folder: Path, frames: int) -> Path:
    """Where the clip of ``frames`` frames is cached: named by every setting that shapes it.
    Matroska, as long recordings are: its index holds the keyframes, where mp4's demuxer loads
    an entry per frame at open (memory that grows with the input's length, in any reader)."""
    key = hashlib.sha1(repr(sorted(CLIP.items())).encode()).hexdigest()[:8]
    return folder / f"input-{CLIP['width']}x{CLIP['height']}-{frames}f-{key}.mkv"


def generate(path: Path, frames: int) -> None:
    """Render and encode the clip frame by frame (never holding it), then give it its name; a
    half-written file never takes the final name, so a cached clip is always complete."""
    scene = make_clip(CLIP["width"], CLIP["height"], CLIP["period"], CLIP["shake_px"],
                      CLIP["shake_deg"], objects=CLIP["objects"], seed=CLIP["seed"],
                      fps=CLIP["fps"])
    partial = path.with_suffix(".partial.mkv")
    with av.open(str(partial), "w") as container:
        stream = container.add_stream("libx264", rate=Fraction(CLIP["fps"]))
        stream.width, stream.height, stream.pix_fmt = scene.width, scene.height, "yuv420p"
        stream.options = {"crf": str(CLIP["crf"]), "preset": CLIP["preset"]}
        for index in range(frames):
            picture = av.VideoFrame.from_ndarray(scene.frame(index % len(scene)), format="bgr24")
            container.mux(stream.encode(picture))
            if (index + 1) % EVERY == 0:
                log(f"generated {index + 1} / {frames} frames")
        container.mux(stream.encode(None))
    partial.rename(path)


# -- memory sampling -----------------------------------------------------------------------


@dataclass
class Sample:
    """This process's memory after ``frame`` frames of ``phase``, ``seconds`` into the run."""

    phase: str
    frame: int
    seconds: float
    rss_mib: float  # VmRSS: resident now
    peak_mib: float  # VmHWM: the most ever resident


def memory_mib() -> tuple[float, float]:
    """(VmRSS, VmHWM) of this process in MiB, from /proc/self/status."""
    fields = {}
    with open("/proc/self/status") as status:
        for line in status:
            if line.startswith(("VmRSS:", "VmHWM:")):
                name, value = line.split(":", 1)
                fields[name] = int(value.split()[0]) / 1024.0  # kB
    return fields["VmRSS"], fields["VmHWM"]


class Sampler:
    """Bus subscriber: reads /proc only at the checkpoints (frame 1,000, every 10,000 and the
    last, when the container gives the count), so the per-frame cost on the posting thread is
    a few comparisons."""

    def __init__(self):
        self.started = time.perf_counter()
        self.samples: list[Sample] = []
        self.lock = threading.Lock()

    def __call__(self, message: messages.Progress) -> None:
        if message.frame == REFERENCE or message.frame % EVERY == 0 or \
                message.frame == message.total:
            self.take(message.phase, message.frame)
            log(f"{message.phase} {message.frame} frames, {message.fps:.0f} fps, "
                f"RSS {self.samples[-1].rss_mib:.1f} MiB")

    def take(self, phase: str, frame: int) -> None:
        rss, peak = memory_mib()
        with self.lock:
            self.samples.append(Sample(phase, frame, time.perf_counter() - self.started, rss,
                                       peak))


# -- the run and its report ----------------------------------------------------------------


def soak(source: Path, target: Path) -> tuple[RunSummary, list[Sample]]:
    """Run the default pipeline on ``source`` with a sampler on the bus; sample once more after
    the run returns (its summary, holding the camera path, still alive)."""
    bus = messages.Bus()
    sampler = Sampler()
    bus.subscribe(sampler, messages.Progress)
    summary = stabflow.Pipeline.from_yaml(None).run(source, target, overwrite=True, bus=bus)
    sampler.take("end", summary.frames)
    return summary, sampler.samples


def child(source: Path, target: Path) -> dict:
    """One run, in this process (a child of the soak): its figures as JSON-ready data."""
    summary, samples = soak(source, target)
    return {"frames": summary.frames, "seconds": summary.seconds, "fps": summary.fps,
            "samples": [asdict(s) for s in samples]}


def run_child(source: Path, target: Path) -> dict:
    """:func:`child` in a fresh process, so each run's peak is its own (a peak cannot be
    reset, and a two-pass run's frame 1,000 comes before its encoder exists)."""
    output = subprocess.run([sys.executable, __file__, "--child", str(source), str(target)],
                            check=True, capture_output=True, text=True).stdout
    return json.loads(output)


def figures(short: dict, long: dict) -> dict:
    """The report's numbers: the long run's end peak against the peak of the same pipeline on
    the stream's first 1,000 frames."""
    reference, end = short["samples"][-1], long["samples"][-1]
    ratio = end["peak_mib"] / reference["peak_mib"]
    return {"frames": long["frames"], "seconds": long["seconds"], "fps": long["fps"],
            "reference_frames": short["frames"], "reference_peak_mib": reference["peak_mib"],
            "peak_ratio": ratio, "rss_ratio": end["rss_mib"] / reference["rss_mib"],
            "tolerance": TOLERANCE, "verdict": "PASS" if ratio <= TOLERANCE else "FAIL",
            "samples": long["samples"], "reference_samples": short["samples"]}


def table(result: dict) -> str:
    """Markdown table: one row per sample of the long run, with RSS and peak relative to the
    end of the 1,000-frame run."""
    samples = result["samples"]
    reference = result["reference_samples"][-1]
    lines = ["| phase | frame | s | RSS MiB | RSS / 1000-frame run | peak MiB | peak / 1000-frame "
             "run |",
             "|---|---|---|---|---|---|---|"]
    for s in samples:
        lines.append(f"| {s['phase']} | {s['frame']} | {s['seconds']:.1f} | {s['rss_mib']:.1f} | "
                     f"{s['rss_mib'] / reference['rss_mib']:.3f} | {s['peak_mib']:.1f} | "
                     f"{s['peak_mib'] / reference['peak_mib']:.3f} |")
    return "\n".join(lines)


def print_report(result: dict) -> None:
    print("## stabflow soak\n")
    print(f"Command: `{result['command']}`  \nCommit: {result['git']}; input: "
          f"{result['input']}\n")
    print(f"{result['frames']} frames in {result['seconds']:.1f} s ({result['fps']:.1f} fps)\n")
    print(table(result))
    print(f"\nEnd peak / peak of the {REFERENCE}-frame run "
          f"({result['reference_peak_mib']:.1f} MiB): {result['peak_ratio']:.3f} "
          f"(target <= {TOLERANCE:.2f}): {result['verdict']}; end RSS / its end RSS: "
          f"{result['rss_ratio']:.3f}")


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["--child"]:
        print(json.dumps(child(Path(argv[1]), Path(argv[2]))))
        return 0
    args = parse_args(argv)
    revision = tools.git_revision()  # now: others may commit while a long soak runs
    args.out.mkdir(parents=True, exist_ok=True)
    runs = {}
    for frames in (REFERENCE, args.frames):
        source = input_path(args.out, frames)
        if not source.exists():
            log(f"generating {source} ({frames} frames)")
            generate(source, frames)
        log(f"running the default pipeline on {source} (a process of its own)")
        runs[frames] = run_child(source, args.out / f"output-{frames}.{args.container}")
    result = {"command": shlex.join([".venv/bin/python", "bench/soak.py", *argv]),
              "git": revision, "input": str(source),
              **figures(runs[REFERENCE], runs[args.frames])}
    print_report(result)
    if args.json:
        args.json.write_text(json.dumps(result, indent=2))
        log(f"wrote {args.json}")
    return 0 if result["verdict"] == "PASS" else 1


if __name__ == "__main__":
    sys.exit(main())
