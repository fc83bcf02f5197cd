"""Synthetic shaky clips with ground truth, for tests, ``make demo`` and the benchmark.

A static textured background is filmed by a camera whose accumulated pose follows an optional
linear pan plus random shake in translation and roll; optional textured objects move across the
frame on their own, and an optional followed subject stays near the frame's centre from the first
frame to the last (the camera follows it, so its shake is not the camera's). Poses use the runner's meaning exactly: ``poses[t]`` is the transform mapping
a point of frame 0 to where it is seen in frame t (``path[t] = motion_t @ path[t-1]``,
``path[0]`` = identity), in the centre-origin convention of :mod:`stabflow.geometry`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from fractions import Fraction
from typing import Iterator

import cv2
import numpy as np

from .geometry import RigidTransform, Transform, wrap_angle
from .media import Frame, Picture, Proxy, VideoStream


@dataclass
class MovingObject:
    """A textured rectangle or disc sliding across the frame in frame coordinates."""

    texture: np.ndarray  # (h, w, 3) uint8
    mask: np.ndarray  # (h, w) uint8, 255 inside the object
    start: np.ndarray  # (2,) centre-origin position of the object's centre in frame 0
    velocity: np.ndarray  # (2,) px per frame


@dataclass
class SyntheticClip:
    """A generated clip: ``poses`` (N, 3) true accumulated ``(x, y, θ)``, ``motions`` the true
    frame-to-frame transforms (``motions[0]`` is the identity)."""

    width: int
    height: int
    fps: float
    poses: np.ndarray
    motions: list[RigidTransform]
    background: np.ndarray = field(repr=False)
    objects: list[MovingObject] = field(default_factory=list, repr=False)
    intended: np.ndarray | None = field(default=None, repr=False)  # (N, 3) the aim, no shake
    kind: type[Transform] = RigidTransform  # what ``poses`` are vectors of

    def __len__(self) -> int:
        return len(self.poses)

    def frame(self, index: int) -> np.ndarray:
        """Frame ``index`` as (H, W, 3) BGR uint8."""
        pose = self.kind.from_vector(self.poses[index])
        # Output pixel p shows the background at pose⁻¹(p); the background's centre is frame 0's.
        bh, bw = self.background.shape[:2]
        to_background = np.array([[1.0, 0, (bw - self.width) / 2.0],
                                  [0, 1.0, (bh - self.height) / 2.0], [0, 0, 1.0]])
        to_frame0 = to_background @ pose.inverse.to_pixels(self.width, self.height)
        flags, size = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP, (self.width, self.height)
        if pose.is_affine:
            image = cv2.warpAffine(self.background, to_frame0[:2], size, flags=flags,
                                   borderMode=cv2.BORDER_REFLECT)
        else:
            image = cv2.warpPerspective(self.background, to_frame0, size, flags=flags,
                                        borderMode=cv2.BORDER_REFLECT)
        for obj in self.objects:
            self._paste(image, obj, obj.start + obj.velocity * index)
        return image

    def frames(self) -> Iterator[np.ndarray]:
        for index in range(len(self)):
            yield self.frame(index)

    def stream(self) -> VideoStream:
        """The clip as a stream, for a chain's ``start``: its size, rate and frame count (a
        time base of one frame)."""
        rate = Fraction(self.fps).limit_denominator(1001)
        return VideoStream(self.width, self.height, rate, 1 / rate, "gray", frames=len(self))

    def video_frame(self, index: int) -> Frame:
        """Frame ``index`` as a pipeline :class:`Frame` of its :meth:`stream`: one grey plane
        (the luma :func:`make_proxy` measures on), pts = index."""
        grey = cv2.cvtColor(self.frame(index), cv2.COLOR_BGR2GRAY)
        return Frame(index, index, 1 / Fraction(self.fps).limit_denominator(1001),
                     Picture([grey], [(1.0, 1.0)], self.width, self.height, [0.0]))

    def object_mask(self, index: int) -> np.ndarray:
        """(H, W) bool, True where a moving object covers frame ``index``."""
        covered = np.zeros((self.height, self.width, 3), np.uint8)
        for obj in self.objects:
            solid = MovingObject(np.full_like(obj.texture, 255), obj.mask, obj.start, obj.velocity)
            self._paste(covered, solid, obj.start + obj.velocity * index)
        return covered[:, :, 0] > 127

    def _paste(self, image: np.ndarray, obj: MovingObject, centre: np.ndarray) -> None:
        """Blend ``obj`` centred at ``centre``, touching only its bounding box."""
        h, w = obj.mask.shape
        left = centre[0] + (self.width - 1) / 2.0 - (w - 1) / 2.0
        top = centre[1] + (self.height - 1) / 2.0 - (h - 1) / 2.0
        x0, y0 = max(int(np.floor(left)) - 1, 0), max(int(np.floor(top)) - 1, 0)
        x1, y1 = min(int(np.ceil(left)) + w + 1, self.width), min(int(np.ceil(top)) + h + 1,
                                                                  self.height)
        if x1 <= x0 or y1 <= y0:
            return
        shift = np.array([[1.0, 0, left - x0], [0, 1.0, top - y0]])
        size = (x1 - x0, y1 - y0)
        texture = cv2.warpAffine(obj.texture, shift, size, flags=cv2.INTER_LINEAR)
        alpha = cv2.warpAffine(obj.mask, shift, size, flags=cv2.INTER_LINEAR)[:, :, None] / 255.0
        region = image[y0:y1, x0:x1]
        region[:] = (region * (1 - alpha) + texture * alpha + 0.5).astype(np.uint8)


def make_clip(width: int = 160, height: int = 120, n_frames: int = 60, shake_px: float = 4.0,
              shake_deg: float = 1.0, pan_px_per_frame: tuple[float, float] = (0.0, 0.0),
              objects: int = 0, object_area: float = 0.2, seed: int = 0,
              fps: float = 30, sway_px: float = 0.0, sway_seconds: float = 4.0,
              subject_area: float = 0.0, subject_busy: bool = True,
              background_contrast: float = 1.0) -> SyntheticClip:
    """A shaky clip: shake is i.i.d. Gaussian on top of the intended motion (std ``shake_px``
    per axis of the frame and ``shake_deg`` of roll about the frame's centre), relative to
    frame 0. The intended motion is a linear pan plus, with ``sway_px``, a slow sway: x swings
    by ±``sway_px`` (y by half) over ``sway_seconds``. ``objects`` discs/rectangles together
    cover ``object_area`` of the frame and cross it. ``subject_area`` > 0 adds a followed
    subject of that share of the frame (busy: textured; else a plain, lightly shaded
    rectangle) held near the centre with a slow drift, in every frame: it does not share the
    camera's shake. ``background_contrast`` < 1 scales the background's contrast about its
    mean and softens it (a weak, low-contrast scene)."""
    rng = np.random.default_rng(seed)
    steps = np.arange(n_frames)[:, None]
    intended = np.zeros((n_frames, 3))
    intended[:, :2] = steps * np.asarray(pan_px_per_frame, dtype=np.float64)
    phase = 2 * np.pi * steps[:, 0] / (sway_seconds * fps)
    intended[:, 0] += sway_px * np.sin(phase)
    intended[:, 1] += 0.5 * sway_px * (1 - np.cos(phase))
    shake = rng.normal(size=(n_frames, 3)) * [shake_px, shake_px, np.radians(shake_deg)]
    # The shake acts in the frame, after the intended motion: a roll about the frame's centre
    # (the optical axis) and a shift in its pixels, wherever the pan has taken the camera. The
    # first frame shakes like every other; poses, and the intended motion with them, are then
    # taken relative to the first frame's view, as the runner's path is.
    aims = [RigidTransform.from_vector(aim) for aim in intended]
    views = [RigidTransform.from_vector(jolt) @ aim for jolt, aim in zip(shake, aims)]
    first = views[0].inverse
    transforms = [RigidTransform()] + [view @ first for view in views[1:]]
    poses = np.array([transform.vector for transform in transforms])
    intended = np.array([(aim @ first).vector for aim in aims])
    motions = [RigidTransform()] + [transforms[t] @ transforms[t - 1].inverse
                                    for t in range(1, n_frames)]

    # The background must cover every frame corner seen through pose⁻¹.
    corners = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * [width / 2.0, height / 2.0]
    seen = np.concatenate([t.inverse(corners) for t in transforms])
    half = np.abs(seen).max(axis=0) + 8
    background = textured_image(int(2 * half[0]) + 1, int(2 * half[1]) + 1, rng)
    if background_contrast != 1.0:
        background = weakened(background, background_contrast)
    movers = moving_objects(width, height, n_frames, objects, object_area, rng)
    if subject_area > 0:
        movers.append(followed_subject(width, height, n_frames, subject_area, subject_busy, rng))
    return SyntheticClip(width, height, fps, poses, motions, background, movers, intended)


def textured_image(width: int, height: int, rng: np.random.Generator) -> np.ndarray:
    """Multi-scale colour noise plus random shapes: many SIFT features at every scale."""
    image = np.zeros((height, width, 3), np.float32)
    for cell in (48, 16, 6, 3):
        small = rng.random((height // cell + 2, width // cell + 2, 3)).astype(np.float32)
        layer = cv2.resize(small, None, fx=cell, fy=cell, interpolation=cv2.INTER_CUBIC)
        image += layer[:height, :width] * (cell ** 0.5)
    image = cv2.normalize(image, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    for _ in range(width * height // 900):
        colour = tuple(int(c) for c in rng.integers(0, 256, 3))
        x, y = int(rng.integers(0, width)), int(rng.integers(0, height))
        size = int(rng.integers(3, 14))
        if rng.random() < 0.5:
            cv2.circle(image, (x, y), size, colour, -1, cv2.LINE_AA)
        else:
            cv2.rectangle(image, (x, y), (x + size, y + int(rng.integers(3, 14))), colour, -1)
    return cv2.GaussianBlur(image, (0, 0), 0.8)


def moving_objects(width, height, n_frames, count, area, rng) -> list[MovingObject]:
    """``count`` textured discs and rectangles covering ``area`` of the frame together, each
    crossing it horizontally during the clip."""
    movers = []
    for index in range(count):
        side = int(np.sqrt(area * width * height / count))
        is_disc = index % 2 == 1
        aspect = 1.0 if is_disc else rng.uniform(0.7, 1.4)
        w, h = int(side * np.sqrt(aspect)), int(side / np.sqrt(aspect))
        texture = textured_image(w, h, rng)
        mask = np.zeros((h, w), np.uint8)
        if is_disc:
            cv2.circle(mask, (w // 2, h // 2), w // 2, 255, -1, cv2.LINE_AA)
        else:
            mask[:] = 255
        # Cross the frame horizontally during the clip, on a random row, starting inside it.
        travel = width - w
        direction = 1 if index % 2 == 0 else -1
        start = np.array([-direction * travel / 2.0, rng.uniform(-0.3, 0.3) * (height - h)])
        velocity = np.array([direction * travel / max(n_frames - 1, 1), rng.uniform(-0.3, 0.3)])
        movers.append(MovingObject(texture, mask, start, velocity))
    return movers


def weakened(image: np.ndarray, contrast: float) -> np.ndarray:
    """``image`` with its contrast scaled by ``contrast`` about the mean and softened by a blur
    of 1.2 px: what a low-contrast floor or sky gives a feature detector."""
    mean = image.reshape(-1, 3).mean(axis=0)
    scaled = (image.astype(np.float32) - mean) * contrast + mean
    return cv2.GaussianBlur(np.clip(scaled + 0.5, 0, 255).astype(np.uint8), (0, 0), 1.2)


def followed_subject(width, height, n_frames, area, busy, rng) -> MovingObject:
    """A subject covering ``area`` of the frame near its centre, drifting slowly (a tenth of the
    frame over the clip): what the camera follows. Busy: strongly textured (more and better
    features than the scene); plain: a flat colour with a soft shading."""
    side = np.sqrt(area * width * height)
    w, h = max(4, int(side * 1.2)), max(4, int(side / 1.2))
    if busy:
        texture = textured_image(w, h, rng)
    else:
        shade = np.linspace(0.8, 1.0, w, dtype=np.float32)[None, :, None]
        colour = rng.integers(60, 200, 3).astype(np.float32)
        texture = np.broadcast_to(shade * colour, (h, w, 3)).astype(np.uint8).copy()
    mask = np.full((h, w), 255, np.uint8)
    start = rng.uniform(-0.05, 0.05, 2) * [width, height]
    velocity = rng.uniform(-1.0, 1.0, 2) * [width, height] * 0.1 / max(n_frames - 1, 1)
    return MovingObject(texture, mask, start, velocity)


def make_proxy(frame: np.ndarray, width: int, index: int = 0) -> Proxy:
    """The analysis proxy of a BGR (or grey) frame, built exactly as the runner builds it."""
    grey = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY) if frame.ndim == 3 else frame
    height, frame_width = grey.shape
    return Proxy.from_picture(Picture([grey], [(1.0, 1.0)], frame_width, height, [0]), width,
                              index)


def trajectory_error(estimated_poses, true_poses) -> tuple[float, float]:
    """RMS translation error (px, over both axes) and RMS rotation error (degrees)."""
    estimated = np.asarray(estimated_poses, dtype=np.float64).reshape(-1, 3)
    true = np.asarray(true_poses, dtype=np.float64).reshape(-1, 3)
    translation = np.sqrt(np.mean(np.sum((estimated[:, :2] - true[:, :2]) ** 2, axis=1)))
    rotation = np.degrees(np.sqrt(np.mean(wrap_angle(estimated[:, 2] - true[:, 2]) ** 2)))
    return float(translation), float(rotation)


def motion_error(estimated: Transform, true: Transform) -> tuple[float, float]:
    """Error of a frame-to-frame estimate: (|Δ translation| px, |Δθ| degrees)."""
    e, t = RigidTransform.from_params(estimated.params), RigidTransform.from_params(true.params)
    return (float(np.hypot(*(e.translation - t.translation))),
            float(abs(np.degrees(wrap_angle(e.theta - t.theta)))))
