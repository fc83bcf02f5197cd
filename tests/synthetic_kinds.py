"""Synthetic clips whose camera moves by steps of any transform kind, with ground truth.

:mod:`stabflow.synthetic` films its background through poses of any kind (``SyntheticClip.kind``);
here each frame-to-frame step is a random transform of a chosen kind (translation, rigid, similarity, affine or
homography), so the motion models' recovered steps can be checked against the truth. Poses keep
the runner's meaning: ``poses[t]`` maps a point of frame 0 to where it is seen in frame t.
"""

from __future__ import annotations

import numpy as np

from stabflow.geometry import Transform
from stabflow.synthetic import SyntheticClip, moving_objects, textured_image

# Standard deviation of each component of a random step: a handheld camera at 30 fps.
STEP_SPREAD = {"x": 3.0, "y": 3.0, "theta": np.radians(1.0), "scale": 0.02, "aspect": 0.01,
               "shear": 0.01}
IDENTITY = {"x": 0.0, "y": 0.0, "theta": 0.0, "scale": 1.0, "aspect": 1.0, "shear": 0.0,
            "px": 0.0, "py": 0.0}


def random_step(kind: type[Transform], rng: np.random.Generator, width: int) -> Transform:
    """One frame-to-frame step of ``kind``, every component drawn around its identity value;
    the perspective terms are those of a 1° pan or tilt of a camera whose focal length is the
    frame's width."""
    tilt = np.radians(1.0) / width
    spread = dict(STEP_SPREAD, px=tilt, py=tilt)
    vector = [IDENTITY[c] + rng.normal() * spread[c] for c in kind.components]
    return kind.from_vector(vector)


def make_kind_clip(kind: type[Transform], width: int = 160, height: int = 120,
                   n_frames: int = 8, objects: int = 0, object_area: float = 0.15,
                   seed: int = 0) -> SyntheticClip:
    """A clip of random ``kind`` steps; ``objects`` textured movers together cover
    ``object_area`` of the frame and cross it during the clip."""
    rng = np.random.default_rng(seed)
    motions = [kind()]
    transforms = [kind()]
    for _ in range(1, n_frames):
        motions.append(random_step(kind, rng, width))
        transforms.append(motions[-1] @ transforms[-1])
    corners = frame_corners(width, height)
    seen = np.concatenate([t.inverse(corners) for t in transforms])
    half = np.abs(seen).max(axis=0) + 8
    background = textured_image(int(2 * half[0]) + 1, int(2 * half[1]) + 1, rng)
    movers = moving_objects(width, height, n_frames, objects, object_area, rng)
    poses = np.array([t.vector for t in transforms])
    return SyntheticClip(width, height, 30.0, poses, motions, background, movers, kind=kind)


def frame_corners(width: int, height: int) -> np.ndarray:
    """The four corners of a frame, centre-origin."""
    return np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * [width / 2.0, height / 2.0]


def corner_error(estimated: Transform, true: Transform, width: int, height: int) -> float:
    """Largest distance between where the two transforms put a frame corner (px)."""
    corners = frame_corners(width, height)
    return float(np.linalg.norm(estimated(corners) - true(corners), axis=1).max())
