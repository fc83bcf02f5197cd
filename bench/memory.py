"""Memory benchmark: stabflow's peak RSS against the plain transcode's, at 1080p and 4K, and
against the clip's length (issue 9, point 4).

Each run is a process of its own, timed and measured by ``bench/peak_rss.py`` as in
``bench/run.py``: the plain transcode is :func:`bench.tools.plain_transcode` (ffmpeg, libx264
medium crf 18, audio copied), stabflow is the pipeline (``default``) through
``bench/stabflow_job.py`` with the same encoder settings. The targets:

- 1080p (``dog_lawn_1080p`` from the real clips, else a generated 1080p clip): stabflow's
  peak ≤ the transcode's + 150 MiB;
- a generated 3840x2160 clip: ≤ the transcode's + 400 MiB;
- flat with length: on generated 1080p clips of 150 and 600 frames (the same scene, the second
  longer), stabflow's peak above the transcode's grows by at most :data:`LENGTH_SLACK_MIB`.
  Measured against the transcode because FFmpeg's own peak rises on the longer clip: decoding
  it alone (``ffmpeg -i ... -f null -``) peaks at 95 MiB over its first 150 frames and 101 MiB
  over all 600, in steps at its later keyframes (its largest packets) and flat between them;
  the transcode's peak rises 7 MiB. stabflow decodes twice, so it meets that rise twice.

Run: ``.venv/bin/python bench/memory.py [--clips DIR] [--out bench-out/memory] [--repeat N]
[--only 1080p,4k,length] [--pipeline default] [--json FILE]``. Prints a table; exits 0 when
every target is met, 1 otherwise. Generated clips are cached under ``<out>/clips``.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import shlex
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))  # `bench` as a package

from bench import clips as clip_sources  # noqa: E402
from bench import tools  # noqa: E402
from bench.clips import GeneratedSpec  # noqa: E402

#: The issue's allowances over the plain transcode's peak, MiB.
ALLOWANCE_1080P_MIB = 150
ALLOWANCE_4K_MIB = 400
#: How much more stabflow's peak may exceed the transcode's on the long clip than on the short
#: one (run-to-run noise of a peak: a few MiB), MiB.
LENGTH_SLACK_MIB = 8
REAL_1080P = "dog_lawn_1080p"
SPECS = {
    "1080p": GeneratedSpec("gen_static_1080p", "still", 1920, 1080, frames=120, shake_px=12.0,
                           seed=3, role="1080p memory"),
    "4k": GeneratedSpec("gen_static_2160p", "still", 3840, 2160, frames=120, shake_px=24.0,
                        seed=3, role="4K memory"),
    "short": GeneratedSpec("gen_static_1080p_150", "still", 1920, 1080, frames=150,
                           shake_px=12.0, seed=3, role="memory vs length"),
    "long": GeneratedSpec("gen_static_1080p_600", "still", 1920, 1080, frames=600,
                          shake_px=12.0, seed=3, role="memory vs length"),
}
CHECKS = ("1080p", "4k", "length")
STARTED = time.perf_counter()


def parse_args(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--clips", type=Path, default=ROOT.parent / "shared" / "clips",
                        help=f"folder of real clips, for {REAL_1080P} (default ../shared/clips; "
                             "a generated 1080p clip if absent)")
    parser.add_argument("--out", type=Path, default=ROOT / "bench-out" / "memory",
                        help="outputs, logs and generated clips (default bench-out/memory)")
    parser.add_argument("--repeat", type=int, default=1,
                        help="rounds per clip (the transcode, then stabflow); the peak is the "
                             "largest, the time the median (default 1)")
    parser.add_argument("--only", action="append", default=[], metavar="CHECK",
                        help=f"only these checks ({', '.join(CHECKS)}); repeatable or "
                             "comma-separated")
    parser.add_argument("--pipeline", default="default",
                        help="the stabflow pipeline (stabflow/pipelines/<name>.yaml; default: default)")
    parser.add_argument("--json", type=Path, metavar="FILE", help="also write the figures here")
    args = parser.parse_args(argv)
    args.only = [name for item in args.only for name in item.split(",") if name] or list(CHECKS)
    unknown = set(args.only) - set(CHECKS)
    if unknown:
        parser.error(f"--only: no check {', '.join(sorted(unknown))} (checks: "
                     f"{', '.join(CHECKS)})")
    if args.repeat < 1:
        parser.error("--repeat must be at least 1")
    return args


def log(text: str) -> None:
    """Progress on stderr, so stdout holds only the report."""
    print(f"[{time.perf_counter() - STARTED:7.1f} s] {text}", file=sys.stderr, flush=True)


def generated(key: str, out: Path) -> clip_sources.BenchClip:
    spec = SPECS[key]
    folder = out / "clips" / hashlib.sha1(repr(spec).encode()).hexdigest()[:8]
    if not (folder / f"{spec.name}.mp4").exists():
        log(f"generating {spec.name} ({spec.width}x{spec.height}, {spec.frames} frames)")
    return clip_sources.generate(spec, folder)


def clip_1080p(args) -> clip_sources.BenchClip:
    real = [c for c in clip_sources.real_clips(args.clips) if c.name == REAL_1080P]
    return real[0] if real else generated("1080p", args.out)


def measure(clip: clip_sources.BenchClip, args) -> dict:
    """Peak MiB of the plain transcode and of stabflow on ``clip``, and the seconds of each."""
    work = args.out / "work" / clip.name
    work.mkdir(parents=True, exist_ok=True)
    (work / "log.txt").unlink(missing_ok=True)
    plains, runs = [], []
    for round_index in range(args.repeat):  # the two back to back in each round
        log(f"{clip.name}: plain transcode (round {round_index + 1} of {args.repeat})")
        plains.append(tools.plain_transcode(clip.path, work))
        log(f"{clip.name}: stabflow {args.pipeline} (round {round_index + 1} of {args.repeat})")
        runs.append(tools.stabflow(args.pipeline, clip.path, work))
    plain, run = tools.combined(plains), tools.combined(runs)  # median seconds, largest peak
    return {"clip": clip.name, "size": f"{clip.width}x{clip.height}", "frames": clip.frames,
            "transcode_mib": plain.peak_mib, "stabflow_mib": run.peak_mib,
            "difference_mib": run.peak_mib - plain.peak_mib,
            "ratio": run.peak_mib / plain.peak_mib, "transcode_seconds": plain.seconds,
            "stabflow_seconds": run.seconds, "commands": plain.commands + run.commands}


def verdicts(rows: dict[str, dict]) -> list[dict]:
    """The targets, from the rows measured (keyed by check: 1080p, 4k, short, long)."""
    items = []
    for key, allowance in (("1080p", ALLOWANCE_1080P_MIB), ("4k", ALLOWANCE_4K_MIB)):
        if key in rows:
            row = rows[key]
            items.append(_item(f"{row['size']}: peak ≤ transcode + {allowance} MiB",
                               row["difference_mib"] <= allowance,
                               f"{row['clip']}: {row['stabflow_mib']:.0f} MiB against "
                               f"{row['transcode_mib']:.0f} MiB, +{row['difference_mib']:.0f} "
                               f"MiB ({row['ratio']:.2f}×)"))
    if "short" in rows and "long" in rows:
        short, long = rows["short"], rows["long"]
        growth = long["difference_mib"] - short["difference_mib"]
        items.append(_item(f"flat with length: over the transcode, {long['frames']} frames ≤ "
                           f"{short['frames']} frames + {LENGTH_SLACK_MIB} MiB",
                           growth <= LENGTH_SLACK_MIB,
                           f"+{short['difference_mib']:.0f} → +{long['difference_mib']:.0f} MiB "
                           f"({growth:+.0f} MiB); stabflow {short['stabflow_mib']:.0f} → "
                           f"{long['stabflow_mib']:.0f} MiB, transcode "
                           f"{short['transcode_mib']:.0f} → {long['transcode_mib']:.0f} MiB"))
    return items


def _item(target: str, ok: bool, detail: str) -> dict:
    return {"target": target, "status": "PASS" if ok else "FAIL", "detail": detail}


def table(rows: dict[str, dict]) -> str:
    lines = ["| clip | size | frames | transcode peak MiB | stabflow peak MiB | difference MiB | "
             "ratio | transcode s | stabflow s |", "|---|---|---|---|---|---|---|---|---|"]
    for row in rows.values():
        lines.append(f"| {row['clip']} | {row['size']} | {row['frames']} | "
                     f"{row['transcode_mib']:.0f} | {row['stabflow_mib']:.0f} | "
                     f"{row['difference_mib']:+.0f} | {row['ratio']:.2f}× | "
                     f"{row['transcode_seconds']:.1f} | {row['stabflow_seconds']:.1f} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    args = parse_args(argv)
    revision = tools.git_revision()
    args.out.mkdir(parents=True, exist_ok=True)
    clips = {}
    if "1080p" in args.only:
        clips["1080p"] = clip_1080p(args)
    if "4k" in args.only:
        clips["4k"] = generated("4k", args.out)
    if "length" in args.only:
        clips["short"], clips["long"] = generated("short", args.out), generated("long", args.out)
    rows = {key: measure(clip, args) for key, clip in clips.items()}
    items = verdicts(rows)
    command = shlex.join([".venv/bin/python", "bench/memory.py", *argv])
    print("## stabflow memory\n")
    print(f"Command: `{command}`  \nCommit: {revision}; pipeline: {args.pipeline}\n")
    print(table(rows))
    print()
    for item in items:
        print(f"- **{item['status']}** {item['target']}: {item['detail']}")
    if args.json:
        args.json.write_text(json.dumps({"command": command, "git": revision, "rows": rows,
                                         "verdicts": items}, indent=2))
        log(f"wrote {args.json}")
    return 0 if all(item["status"] == "PASS" for item in items) else 1


if __name__ == "__main__":
    sys.exit(main())
