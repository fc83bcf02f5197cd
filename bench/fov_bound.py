"""The most of the picture a border-free stabilizer can keep on each generated bench clip while
removing all of its shake: each frame's perfect correction (the true pose against the intended
one, from the clip's ground truth) through the compensator's own geometry
(:func:`stabflow.geometry.needed_zoom`), the least zoom per frame with no rate limit, and the
share of the input frame that zoom still shows (1 / zoom²). A tool that keeps more of the
picture on a clip leaves shake there, or a border.

Usage: ``python bench/fov_bound.py`` (the clips of ``bench/run.py``, without the 4K one).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.clips import generated_specs, synthetic_clip  # noqa: E402
from stabflow.geometry import RigidTransform, needed_zoom  # noqa: E402


def kept_share(spec) -> np.ndarray:
    """(N,) the share of each input frame a perfect, border-free correction of ``spec`` shows."""
    clip = synthetic_clip(spec)
    warps = [(RigidTransform.from_vector(true) @ RigidTransform.from_vector(intended).inverse)
             .params for true, intended in zip(clip.poses, clip.intended)]
    return 1.0 / needed_zoom(np.array(warps), spec.width, spec.height) ** 2


def main() -> None:
    print("field of view kept by a perfect border-free stabilizer (least zoom per frame):")
    for spec in generated_specs(quick=False, need_1080p=False):
        if spec.width * spec.height > 1920 * 1080:
            continue
        share = kept_share(spec)
        print(f"  {spec.name:24s} mean {share.mean():.3f}  min {share.min():.3f}")


if __name__ == "__main__":
    main()
