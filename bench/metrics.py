"""Neutral quality metrics, computed identically on every video whichever tool made it.

Nothing here uses stabflow's own estimator: the camera motion *seen in a video* is measured with
OpenCV's corner tracker (goodFeaturesToTrack + pyramidal Lucas-Kanade) and a RANSAC similarity
fit, so stabflow and vid.stab outputs are judged by the same third party.

Conventions match :mod:`stabflow.geometry`: centre-origin pixels, y down, θ in radians, and an
accumulated path ``path[t] = motion_t @ path[t-1]`` with ``path[0]`` the identity.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import av
import cv2
import numpy as np

from stabflow.geometry import RigidTransform, area_inside, wrap_angle
from stabflow.synthetic import trajectory_error

#: Fraction of width/height left out on every side for the cropped ITF and for feature search.
MARGIN = 0.10
#: Frames wider than this are downscaled (area) before motion tracking, to keep 1080p cheap.
TRACK_WIDTH = 960
#: Luma at or below this is treated as border fill (stabflow's black is 16) when tracking.
BORDER_LUMA = 24


@dataclass
class VideoMeasure:
    """What one decode of a video yields."""

    frames: int
    itf: float  # dB, whole frames, mean PSNR of consecutive frames (identical pairs skipped)
    itf_crop: float  # dB, the same inside the MARGIN crop
    identical_pairs: int  # consecutive frames that are bit-identical (duplicated frames)
    path: np.ndarray = field(repr=False)  # (N, 3) neutral accumulated camera path
    lost: int = 0  # frame pairs where the neutral estimator found no motion (identity used)


def measure_video(path: Path) -> VideoMeasure:
    """Decode ``path`` once: ITF (whole and cropped) and the neutral camera path."""
    psnr_whole, psnr_crop, identical, lost = [], [], 0, 0
    poses = [np.eye(3)]
    previous = None
    for luma in _luma_frames(path):
        if previous is not None:
            whole, crop = _psnr(previous, luma), _psnr(_crop(previous), _crop(luma))
            if whole is None:
                identical += 1
            else:
                psnr_whole.append(whole)
                psnr_crop.append(crop if crop is not None else whole)
            motion = frame_motion(previous, luma)
            lost += motion is None
            poses.append((np.eye(3) if motion is None else motion) @ poses[-1])
        previous = luma
    accumulated = np.array([[p[0, 2], p[1, 2], np.arctan2(p[1, 0], p[0, 0])] for p in poses])
    return VideoMeasure(len(poses), float(np.mean(psnr_whole)) if psnr_whole else float("nan"),
                        float(np.mean(psnr_crop)) if psnr_crop else float("nan"), identical,
                        accumulated, lost)


def _luma_frames(path: Path):
    """The Y plane of every decoded frame, uint8 (H, W): no colour conversion or range change."""
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        stream.thread_type = "AUTO"
        for frame in container.decode(stream):
            if frame.format.name not in ("yuv420p", "yuvj420p", "yuv422p", "yuv444p", "gray"):
                frame = frame.reformat(format="yuv420p")
            plane = frame.planes[0]
            rows = np.frombuffer(plane, np.uint8).reshape(plane.height, plane.line_size)
            yield np.ascontiguousarray(rows[:, : plane.width])


def _crop(image: np.ndarray) -> np.ndarray:
    h, w = image.shape
    dy, dx = int(h * MARGIN), int(w * MARGIN)
    return image[dy: h - dy, dx: w - dx]


def _psnr(a: np.ndarray, b: np.ndarray) -> float | None:
    """PSNR in dB of two 8-bit images; None when they are identical (PSNR infinite)."""
    mse = np.mean((a.astype(np.float32) - b.astype(np.float32)) ** 2)
    return None if mse == 0 else float(10 * np.log10(255.0 ** 2 / mse))


def frame_motion(previous: np.ndarray, current: np.ndarray) -> np.ndarray | None:
    """3x3 similarity mapping ``previous``'s centre-origin points to ``current``'s, or None.

    Frames wider than TRACK_WIDTH are tracked downscaled. Corners are searched inside the MARGIN crop and away from border fill, so the black edges a
    stabilizer leaves do not get tracked as scene points.
    """
    previous, current, scale = _for_tracking(previous, current)
    h, w = previous.shape
    mask = np.zeros_like(previous)
    dy, dx = int(h * MARGIN), int(w * MARGIN)
    mask[dy: h - dy, dx: w - dx] = 255
    mask[cv2.dilate((previous <= BORDER_LUMA).astype(np.uint8), np.ones((15, 15))) > 0] = 0
    tracked = _track(previous, current, mask, 400, max(8, round(w / 80)), window=15, levels=3)
    if tracked is None:
        return None
    corners, tracked = tracked
    centre = np.array([(w - 1) / 2.0, (h - 1) / 2.0], np.float32)
    src, dst = corners - centre, tracked - centre
    matrix, _ = cv2.estimateAffinePartial2D(src, dst, method=cv2.RANSAC,
                                            ransacReprojThreshold=1.0, maxIters=4000,
                                            confidence=0.999, refineIters=20)
    if matrix is None:
        return None
    matrix[:, 2] *= scale  # back to full-resolution pixels (the linear part is scale-free)
    return np.vstack([matrix, [0.0, 0.0, 1.0]])


def _for_tracking(a: np.ndarray, b: np.ndarray):
    """Both frames downscaled (area) to TRACK_WIDTH if wider, and the scale factor undone later."""
    if a.shape[1] <= TRACK_WIDTH:
        return a, b, 1.0
    scale = a.shape[1] / TRACK_WIDTH
    size = (TRACK_WIDTH, round(a.shape[0] / scale))
    return (*(cv2.resize(im, size, interpolation=cv2.INTER_AREA) for im in (a, b)), scale)


TRACK_GRID = 4  # corners are found per cell of a TRACK_GRID x TRACK_GRID grid


def _corners(a: np.ndarray, mask: np.ndarray, count: int, spacing: int) -> np.ndarray | None:
    """Up to ``count`` Shi-Tomasi corners of ``a`` inside ``mask``, an equal share from each
    cell of a grid, each cell with its own quality threshold: a high-contrast subject cannot
    push a low-contrast scene's corners below a frame-wide threshold, so RANSAC sees the scene
    (frame-wide thresholds made the tracker follow the drone of drone_follow_square)."""
    h, w = a.shape
    found = []
    for row in range(TRACK_GRID):
        for column in range(TRACK_GRID):
            y0, y1 = row * h // TRACK_GRID, (row + 1) * h // TRACK_GRID
            x0, x1 = column * w // TRACK_GRID, (column + 1) * w // TRACK_GRID
            cell = cv2.goodFeaturesToTrack(a[y0:y1, x0:x1], count // TRACK_GRID ** 2, 0.01,
                                           spacing, mask=np.ascontiguousarray(mask[y0:y1, x0:x1]),
                                           blockSize=7)
            if cell is not None:
                found.append(cell + np.array([x0, y0], np.float32))
    return np.concatenate(found) if found else None


def _track(a: np.ndarray, b: np.ndarray, mask: np.ndarray, count: int, spacing: int,
           window: int, levels: int):
    """Corners of ``a`` (inside ``mask``, :func:`_corners`) and where pyramidal Lucas-Kanade
    finds them in ``b``, kept where tracking back lands within half a pixel; None with fewer
    than 12."""
    corners = _corners(a, mask, count, spacing)
    if corners is None or len(corners) < 12:
        return None
    size = (window, window)
    tracked, status, _ = cv2.calcOpticalFlowPyrLK(a, b, corners, None, winSize=size,
                                                  maxLevel=levels)
    back, back_status, _ = cv2.calcOpticalFlowPyrLK(b, a, tracked, None, winSize=size,
                                                    maxLevel=levels)
    good = (status[:, 0] == 1) & (back_status[:, 0] == 1) & \
        (np.linalg.norm((back - corners)[:, 0], axis=1) < 0.5)
    if np.count_nonzero(good) < 12:
        return None
    return corners[good, 0], tracked[good, 0]


def background_residual(video: Path, clean, subject_boxes: np.ndarray, fps: float) -> float:
    """Shake left on the scene behind a followed subject, px: each frame of ``video`` is
    registered to the clean rendering of the same frame (``clean``: the scene at the intended
    motion, no shake, no subject) on background pixels only (corners outside the subject's
    box, grown by a tenth of the frame for what a stabilizer moves it), and the jitter of
    that registration (:func:`jitter`) is the residual. The input scores its whole shake; a
    perfect stabilizer, 0."""
    poses = []
    for index, shown in enumerate(_luma_frames(video)):
        if index >= len(clean):
            break
        reference = cv2.cvtColor(clean.frame(index), cv2.COLOR_BGR2GRAY)
        h, w = reference.shape
        mask = np.zeros_like(reference)
        dy, dx = int(h * MARGIN), int(w * MARGIN)
        mask[dy: h - dy, dx: w - dx] = 255
        x0, y0, x1, y1 = subject_boxes[index]
        grow = w // 10
        mask[max(0, y0 - grow): y1 + grow, max(0, x0 - grow): x1 + grow] = 0
        tracked = _track(reference, shown, mask, 400, max(8, round(w / 80)), window=21, levels=4)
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


def moving_average(values: np.ndarray, window: int) -> np.ndarray:
    """Centred moving average along axis 0. The ends are padded by point reflection, which
    continues a straight line exactly, so a steady pan is not mistaken for jitter at the ends."""
    half = max(0, min(int(window) // 2, len(values) - 1))
    if half == 0:
        return values.copy()
    padded = np.pad(values, [(half, half), (0, 0)], mode="reflect", reflect_type="odd")
    kernel = np.ones(2 * half + 1) / (2 * half + 1)
    return np.column_stack([np.convolve(padded[:, i], kernel, mode="valid")
                            for i in range(values.shape[1])])


def jitter(path: np.ndarray, fps: float) -> tuple[float, float]:
    """Residual jitter of a camera path: RMS of (path − its 1-second moving average), as
    (translation px over both axes, rotation degrees)."""
    path = path.copy()
    path[:, 2] = np.unwrap(path[:, 2])
    shake = path - moving_average(path, round(fps))
    return (float(np.sqrt(np.mean(np.sum(shake[:, :2] ** 2, axis=1)))),
            float(np.degrees(np.sqrt(np.mean(shake[:, 2] ** 2)))))


def residual_motion(path: np.ndarray, intended: str) -> tuple[float, float]:
    """How far a stabilized output's measured path is from the ideal output motion, as RMS
    (translation px, rotation degrees) after removing the best fit of the intended model:
    a constant for a still camera (ideal output: not moving at all), a straight line for a
    linear pan (ideal output: the pan at constant speed, whatever its speed and offset)."""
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


@dataclass
class Framing:
    """How much of each output frame shows the current input frame, and how much of the input
    it shows, from the input-to-output mapping the neutral tracker measures frame by frame."""

    border_mean: float  # share of output pixels that show no part of the current input frame
    border_max: float
    fov_mean: float  # share of the input frame that the output shows
    fov_min: float
    lost: int = 0  # frames where no mapping was found (left out of the figures)


def framing(source: Path, output: Path, every: int = 1) -> Framing | None:
    """Track each output frame back into the input frame it came from (same index): the
    similarity ``M`` with ``input = M(output)``. Output pixels whose ``M`` image lies outside
    the input are border (black, replicated, kept from earlier frames or blurred: none shows
    this frame); the input's area covered by ``M(output frame)`` is the field of view kept.
    Frames whose mapping cannot be found are counted in ``lost`` and left out."""
    borders, fovs, lost = [], [], 0
    for index, (original, shown) in enumerate(zip(_luma_frames(source), _luma_frames(output))):
        if index % every or original.shape != shown.shape:
            continue
        mapping = _output_to_input(shown, original)
        if mapping is None:
            lost += 1
            continue
        border, fov = _coverage(mapping, original.shape[1], original.shape[0])
        borders.append(border)
        fovs.append(fov)
    if not borders:
        return None
    return Framing(float(np.mean(borders)), float(np.max(borders)), float(np.mean(fovs)),
                   float(np.min(fovs)), lost)


def _output_to_input(shown: np.ndarray, original: np.ndarray) -> np.ndarray | None:
    """3x3 similarity taking output pixel coordinates to input pixel coordinates (top-left
    origin), from corners of the output's centre tracked into the input; None if unreliable."""
    shown, original, scale = _for_tracking(shown, original)
    h, w = shown.shape
    mask = np.zeros_like(shown)
    dy, dx = int(h * 0.2), int(w * 0.2)
    mask[dy: h - dy, dx: w - dx] = 255  # the centre: always real picture, whatever the border
    tracked = _track(shown, original, mask, 300, max(6, round(w / 80)), window=21, levels=4)
    if tracked is None:
        return None
    matrix, inliers = cv2.estimateAffinePartial2D(*tracked, method=cv2.RANSAC,
                                                  ransacReprojThreshold=1.0)
    if matrix is None or np.count_nonzero(inliers) < 12:
        return None
    to_full = np.diag([scale, scale, 1.0])
    return to_full @ np.vstack([matrix, [0.0, 0.0, 1.0]]) @ np.linalg.inv(to_full)


def _coverage(mapping: np.ndarray, width: int, height: int) -> tuple[float, float]:
    """(border share of the output, share of the input shown) for ``input = mapping(output)``."""
    frame = np.array([[0, 0], [width, 0], [width, height], [0, height]], np.float64)
    shown_in_input = cv2.perspectiveTransform(frame[None], mapping)[0]
    input_in_output = cv2.perspectiveTransform(frame[None], np.linalg.inv(mapping))[0]
    area = float(width * height)
    covered = area_inside(input_in_output, width, height) / area
    shown = area_inside(shown_in_input, width, height) / area
    return max(0.0, 1.0 - covered), min(1.0, shown)
