"""The fill of one stabflow pipeline (any settings) on generated clips: band PSNR against the
clean scene (:mod:`bench.fill`), stabflow's own border and filled shares, and a PNG contact
sheet of each output's worst-filled frames (input, output, fill mask, error against the clean
scene), for working on a fill (issue 20) without the whole benchmark.

Usage: ``.venv/bin/python bench/fill_sheet.py [PIPELINE] [--clip NAME,...] [--set KEY=VALUE ...]
[--quick] [--frames N] [--out bench-out/fill]``. PIPELINE is a preset's name or a YAML file
(default: ``default``); ``--clip`` takes the names of ``bench/run.py``'s generated clips
(default: every 640x360 one but the long one); ``--set`` as for ``stabflow run``, e.g.
``--set compensator.framing=none --set compensator.border=keep`` or
``--set fill.name=mosaic``. Prints one line per clip (the input's own line is the measure's
floor) and writes ``OUT/<clip>/<label>.png``; ``OUT`` should stay outside git (bench-out/ is
ignored).
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # `bench` as a package

from bench import clips as clip_sources  # noqa: E402
from bench import fill, tools  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent


def parse_args(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("pipeline", nargs="?", default="default",
                        help="a preset's name or a pipeline YAML file (default: default)")
    parser.add_argument("--clip", action="append", default=[], metavar="NAME",
                        help="generated clip(s) by name, repeatable or comma-separated "
                             "(default: every 640x360 one but the long one)")
    parser.add_argument("--set", action="append", default=[], dest="overrides",
                        metavar="KEY=VALUE", help="a pipeline setting, as stabflow run --set")
    parser.add_argument("--quick", action="store_true", help="the short clips (60 frames)")
    parser.add_argument("--frames", type=int, default=4,
                        help="frames per contact sheet (default 4)")
    parser.add_argument("--label", default=None,
                        help="names the outputs and sheets (default: pipeline and settings)")
    parser.add_argument("--out", type=Path, default=ROOT / "bench-out" / "fill",
                        help="clips, outputs and sheets (default bench-out/fill)")
    args = parser.parse_args(argv)
    args.clip = [name for item in args.clip for name in item.split(",") if name]
    args.out = args.out.resolve()  # the jobs run in folders of their own
    return args


def default_clips(specs) -> list[str]:
    return [spec.name for spec in specs if (spec.width, spec.height) == (640, 360)
            and spec.role != "memory vs length"]


def label_of(pipeline: str, overrides: list[str]) -> str:
    """A file-name-safe label for a pipeline and its settings."""
    text = "_".join([Path(pipeline).stem, *overrides])
    return re.sub(r"[^A-Za-z0-9.,+-]+", "_", text).strip("_")[:120]


def line(name: str, what: str, measure: fill.FillMeasure, summary: dict | None = None) -> str:
    def db(value):
        return "—" if value is None else f"{value:+.2f}"

    text = (f"{name:20s} {what:28s} band {measure.band_db or float('nan'):5.1f} dB  centre "
            f"{measure.centre_db or float('nan'):5.1f} dB  gap {db(measure.gap_db)} dB  "
            f"> {fill.WORSE_DB:g} dB worse: {100 * (measure.worse_share or 0):3.0f} %  "
            f"not this frame {100 * (measure.uncovered or 0):4.1f} %")
    if measure.uncovered_db is not None:
        text += f"  those pixels {measure.uncovered_db:.1f} dB"
    if measure.lost:
        text += f"  ({measure.lost} frames not registered)"
    if summary is not None:
        for key in ("border", "filled"):
            value = summary.get(key)
            if value:
                text += f"  own {key} {100 * value['mean']:.1f} / {100 * value['max']:.1f} %"
    return text


def main(argv: list[str] | None = None) -> int:
    args = parse_args(sys.argv[1:] if argv is None else argv)
    specs = clip_sources.generated_specs(args.quick, need_1080p=False)
    by_name = {spec.name: spec for spec in specs}
    names = args.clip or default_clips(specs)
    unknown = [name for name in names if name not in by_name]
    if unknown:
        print(f"no generated clip named {', '.join(unknown)} (there are: "
              f"{', '.join(by_name)})", file=sys.stderr)
        return 2
    label = args.label or label_of(args.pipeline, args.overrides)
    for name in names:
        spec = by_name[name]
        clip = clip_sources.generate(spec, args.out / "clips" / clip_sources.cache_key(spec))
        work = args.out / "work" / name
        work.mkdir(parents=True, exist_ok=True)
        print(line(name, "input (floor)", fill.measure_fill(clip.path, clip.truth)), flush=True)
        run = tools.stabflow(args.pipeline, clip.path, work, tuple(args.overrides), label)
        measure = fill.measure_fill(run.output, clip.truth)
        print(line(name, label[:28], measure, run.extra.get("summary")), flush=True)
        sheet = fill.contact_sheet(
            clip.path, run.output, clip.truth, measure, args.out / name / f"{label}.png",
            f"{name}, stabflow {args.pipeline} {' '.join(args.overrides)}: the {args.frames} "
            f"frames with the lowest band PSNR", args.frames)
        if sheet is not None:
            print(f"{'':20s} sheet: {sheet}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
