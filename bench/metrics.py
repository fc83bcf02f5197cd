"""The benchmark's own measures, beside the neutral ones it shares with ``stabflow metrics``
(:mod:`stabflow.metrics`: ITF, the neutral tracker, jitter, framing): what needs the ground
truth of generated clips (path and step errors, the output's residual motion, the background
residual behind a followed subject) and reading vid.stab's motions.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from stabflow.geometry import RigidTransform, wrap_angle
from stabflow.metrics import (MARGIN, Framing, VideoMeasure, framing, jitter,  # noqa: F401
                              luma_frames, measure_video, track)
from stabflow.synthetic import trajectory_error


def background_residual(video: Path, clean, object_boxes, fps: float) -> float:
    """Shake left on the scene (behind a followed subject, or around moving objects), px: each
    frame of ``video`` is registered to the clean rendering of the same frame (``clean``: the
    scene at the intended motion, no shake, no subject or objects) on background pixels only
    (corners outside ``object_boxes[frame]``, each ``(x0, y0, x1, y1)`` grown by a tenth of the
    frame for what a stabilizer moves it), and the jitter of that registration
    (:func:`jitter`) is the residual. The input scores its whole shake; a perfect stabilizer,
    0, whatever the intended motion."""
    poses = []
    for index, shown in enumerate(luma_frames(video)):
        if index >= len(clean):
            break
        reference = cv2.cvtColor(clean.frame(index), cv2.COLOR_BGR2GRAY)
        h, w = reference.shape
        mask = np.zeros_like(reference)
        dy, dx = int(h * MARGIN), int(w * MARGIN)
        mask[dy: h - dy, dx: w - dx] = 255
        grow = w // 10
        for x0, y0, x1, y1 in object_boxes[index]:
            mask[max(0, y0 - grow): y1 + grow, max(0, x0 - grow): x1 + grow] = 0
        tracked = track(reference, shown, mask, 400, max(8, round(w / 80)), window=21, levels=4)
        matrix = None
        if tracked is not None:
            centre = np.array([(w - 1) / 2.0, (h - 1) / 2.0], np.float32)
            matrix, _ = cv2.estimateAffinePartial2D(tracked[0] - centre, tracked[1] - centre,
                                                    method=cv2.RANSAC, ransacReprojThreshold=1.0)
        if matrix is None:
            poses.append(poses[-1] if poses else np.zeros(3))
            continue
        poses.append([matrix[0, 2], matrix[1, 2], np.arctan2(matrix[1, 0], matrix[0, 0])])
    return jitter(np.array(poses), fps)[0]


def path_residual(desired: np.ndarray, intended: np.ndarray, fps: float) -> float:
    """What :func:`background_residual` measures when the analysis is exact and the warp
    perfect, px: the jitter (:func:`jitter`) of each desired pose relative to the intended one
    (``desired ∘ intended⁻¹``, the output's registration to the clean rendering). Run on a
    smoother fed a generated clip's true camera path, it is the part of the background residual
    that is the smoother's alone."""
    relative = [(RigidTransform.from_vector(d) @ RigidTransform.from_vector(i).inverse).vector
                for d, i in zip(desired, intended)]
    return jitter(np.array(relative), fps)[0]


def residual_motion(path: np.ndarray, intended: str) -> tuple[float, float]:
    """How far a stabilized output's motion (its :attr:`VideoMeasure.centre_path`) is from the
    ideal output motion, as RMS (translation px, rotation degrees) after removing the best fit
    of the intended model: a constant for a still camera (ideal output: not moving at all), a
    straight line for a linear pan (ideal output: the pan at constant speed, whatever its speed
    and offset)."""
    t = np.arange(len(path), dtype=np.float64)
    path = path.copy()
    path[:, 2] = np.unwrap(path[:, 2])
    degree = 0 if intended == "still" else 1
    design = np.vander(t, degree + 1)
    coef, *_ = np.linalg.lstsq(design, path, rcond=None)
    rest = path - design @ coef
    return (float(np.sqrt(np.mean(np.sum(rest[:, :2] ** 2, axis=1)))),
            float(np.degrees(np.sqrt(np.mean(rest[:, 2] ** 2)))))


def path_error(estimated: np.ndarray | None, true: np.ndarray) -> tuple[float, float] | None:
    """Ground-truth camera-path error (RMS px, RMS degrees) over the common frames."""
    if estimated is None or len(estimated) == 0:
        return None
    n = min(len(estimated), len(true))
    return trajectory_error(estimated[:n], true[:n])


def read_vidstab_motions(path: Path) -> np.ndarray | None:
    """vid.stab's per-frame global motion (``global_motions.trf`` written by
    ``vidstabtransform=debug=1``) accumulated into a stabflow-convention camera path.

    Each non-comment line is ``<n> dx dy alpha zoom extra``: the transform of frame i relative
    to frame i-1, the first line being frame 0's (zero). vid.stab corrects a frame by sampling
    the source at ``R(alpha) (p - c) + c - (dx, dy)`` (``transformPlanar``), so the camera moved
    by rotation ``alpha`` about the centre and translation ``-(dx, dy)``; on generated clips this
    reading matches the true frame-to-frame motion to about 0.6 px per axis.
    """
    if not path.exists():
        return None
    motions = []
    for line in path.read_text().splitlines():
        fields = line.split()
        if len(fields) < 4 or fields[0].startswith("#"):
            continue
        try:
            dx, dy, alpha = (float(v) for v in fields[1:4])
        except ValueError:
            continue
        motions.append(RigidTransform(rotation=alpha, translation=(-dx, -dy)))
    if not motions:
        return None
    pose = RigidTransform()
    accumulated = [pose.vector]
    for motion in motions[1:]:
        pose = RigidTransform.from_params(motion.params @ pose.params)
        accumulated.append(pose.vector)
    out = np.array(accumulated)
    out[:, 2] = wrap_angle(out[:, 2])
    return out


def step_error(estimated: np.ndarray | None, true: np.ndarray) -> float | None:
    """RMS error (px, over both axes) of the frame-to-frame motions implied by two paths: unlike
    the path error it does not accumulate, so it tells drift from per-frame noise."""
    if estimated is None or len(estimated) < 2:
        return None
    n = min(len(estimated), len(true))
    errors = []
    for t in range(1, n):
        steps = [RigidTransform.from_vector(p[t]) @ RigidTransform.from_vector(p[t - 1]).inverse
                 for p in (estimated, true)]
        errors.append(steps[0].translation - steps[1].translation)
    return float(np.sqrt(np.mean(np.sum(np.square(errors), axis=1))))


