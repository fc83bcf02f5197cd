"""Followed-subject clips by the dozen: on how many of them the analysis measures the camera
against the scene (camera path within ``--limit`` px RMS of the truth) rather than against the
subject it follows. The table in ``docs/default-chain.md`` (a followed subject) comes from here.

Each row is 18 generated clips (:func:`stabflow.synthetic.make_clip`): a subject of 1/20, 1/10
or 1/4 of the frame held near the centre, busy or plain, under a still, panning or swaying
camera, with 1° of roll shake and translation shake of 3 px per 160 px of width, at the row's
size and background contrast. Each pipeline's analysis stages run over every frame through the
public per-frame step (``Analysis.step``, the proxy built as the runner builds it, at the
pipeline's ``analysis.width``). A cell gives the clips off by more than the limit, and the
worst and the mean path error.

Usage: ``python bench/followed_subject.py [--frames 45] [PIPELINE[:key=value,...] ...]``
(default: the paper's frame-wide features with trust alone, then the default pipeline).
"""

from __future__ import annotations

import argparse
import itertools
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from stabflow.synthetic import make_clip, trajectory_error  # noqa: E402

from bench.analysis_speed import pipeline_from_spec, started_chain  # noqa: E402

#: (width, height, background contrast) of each row.
ROWS = ((640, 360, 1.0), (640, 360, 1 / 3), (640, 360, 1 / 5), (160, 120, 1 / 3),
        (160, 120, 1 / 5))
AREAS = (0.05, 0.1, 0.25)
CAMERAS = ("still", "pan", "sway")
#: Without a grid or per-cell votes: the strongest features frame-wide, weighted by trust alone.
PAPER = "default:features.grid=0,motion.scene_grid=0"


def camera(kind: str, width: int) -> dict:
    """The intended motion, in proportion to the width (at 160 px: a pan of 0.5 px a frame, a
    sway of 5 px)."""
    if kind == "pan":
        return {"pan_px_per_frame": (width / 320, width / 1280)}
    if kind == "sway":
        return {"sway_px": width / 32}
    return {}


def path_error(spec: str, clip) -> float:
    """RMS translation error (px) of ``spec``'s analysis of ``clip`` against its true path."""
    chain = started_chain(pipeline_from_spec(spec), clip.stream())
    path = [chain.step(chain.proxy(clip.video_frame(index))).pose.vector
            for index in range(len(clip))]
    return trajectory_error(path, clip.poses)[0]


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("pipelines", nargs="*", default=[PAPER, "default"])
    parser.add_argument("--frames", type=int, default=45)
    parser.add_argument("--limit", type=float, default=0.5, help="px RMS")
    args = parser.parse_args(argv)
    print(f"clips off by more than {args.limit} px RMS, of 18 per row (worst and mean path "
          f"error):")
    print("| clips | " + " | ".join(args.pipelines) + " |")
    print("|---" * (len(args.pipelines) + 1) + "|")
    for width, height, contrast in ROWS:
        errors = {spec: [] for spec in args.pipelines}
        for seed, (area, busy, kind) in enumerate(itertools.product(AREAS, (True, False),
                                                                    CAMERAS)):
            clip = make_clip(width, height, args.frames, shake_px=3.0 * width / 160,
                             shake_deg=1.0, subject_area=area, subject_busy=busy,
                             background_contrast=contrast, seed=seed, **camera(kind, width))
            for spec in args.pipelines:
                errors[spec].append(path_error(spec, clip))
        cells = [f"{np.count_nonzero(np.array(e) > args.limit)} (worst {max(e):.2f} px, "
                 f"mean {np.mean(e):.3f})" for e in errors.values()]
        print(f"| {width}x{height}, background contrast {contrast:.2g} | " + " | ".join(cells)
              + " |", flush=True)


if __name__ == "__main__":
    main()
