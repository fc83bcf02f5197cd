"""Planar transforms, in the style of scikit-image: ``params`` (3x3), ``inverse``, ``__call__``,
``residuals``.

Convention, stated once for the whole project: points are ``(x, y)`` rows of an ``(N, 2)`` array,
in pixels of the full-resolution frame, x to the right, y down, **origin at the frame centre**.
Angles are radians; a positive angle turns +x towards +y (clockwise on screen). A frame-to-frame
transform maps a point of the previous frame to where it is seen in the current frame.
Centring the origin keeps a pure roll a pure rotation, so the smoother sees roll only in θ.
"""

from __future__ import annotations

import numpy as np


class Transform:
    """A projective transform of the plane given by its 3x3 matrix (points are column vectors)."""

    def __init__(self, params: np.ndarray | None = None):
        self.params = np.eye(3) if params is None else np.asarray(params, dtype=np.float64)

    def __call__(self, points: np.ndarray) -> np.ndarray:
        points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        mapped = points @ self.params[:2, :2].T + self.params[:2, 2]
        w = points @ self.params[2, :2] + self.params[2, 2]
        return mapped / w[:, None]

    @property
    def inverse(self) -> "Transform":
        return Transform(np.linalg.inv(self.params))

    def residuals(self, src: np.ndarray, dst: np.ndarray) -> np.ndarray:
        """Distance from ``self(src)`` to ``dst`` for each point pair."""
        return np.linalg.norm(self(src) - np.asarray(dst, dtype=np.float64).reshape(-1, 2), axis=1)

    def __matmul__(self, other: "Transform") -> "Transform":
        """``a @ b`` applies ``b`` first, then ``a``."""
        return Transform(self.params @ other.params)

    def to_pixels(self, width: int, height: int, scale_x: float = 1.0, scale_y: float = 1.0):
        """The 2x3 matrix acting on top-left-origin pixel coordinates of a plane ``scale_x`` by
        ``scale_y`` times the frame size (0.5 for 4:2:0 chroma), for ``cv2.warpAffine``."""
        cx, cy = (width - 1) / 2.0, (height - 1) / 2.0
        to_centre = np.array([[1 / scale_x, 0, -cx], [0, 1 / scale_y, -cy], [0, 0, 1]])
        back = np.array([[scale_x, 0, cx * scale_x], [0, scale_y, cy * scale_y], [0, 0, 1]])
        # Chroma samples sit at (i + 0.5) / scale - 0.5 luma positions; the half-pixel terms cancel
        # for scale 1 and are below a chroma sample's precision otherwise.
        return (back @ self.params @ to_centre)[:2]


class RigidTransform(Transform):
    """Rotation by ``theta`` about the origin followed by translation ``(dx, dy)``: eq. (7)."""

    def __init__(self, theta: float = 0.0, dx: float = 0.0, dy: float = 0.0):
        c, s = np.cos(theta), np.sin(theta)
        super().__init__(np.array([[c, -s, dx], [s, c, dy], [0.0, 0.0, 1.0]]))

    @classmethod
    def from_params(cls, params: np.ndarray) -> "RigidTransform":
        """The rigid transform nearest to a 3x3 matrix's linear part (its rotation angle)."""
        params = np.asarray(params, dtype=np.float64)
        theta = np.arctan2(params[1, 0] - params[0, 1], params[0, 0] + params[1, 1])
        return cls(theta, params[0, 2], params[1, 2])

    @classmethod
    def from_vector(cls, pose: np.ndarray) -> "RigidTransform":
        """From a camera-path sample ``(x, y, theta)``."""
        return cls(pose[2], pose[0], pose[1])

    @property
    def theta(self) -> float:
        return float(np.arctan2(self.params[1, 0], self.params[0, 0]))

    @property
    def translation(self) -> np.ndarray:
        return self.params[:2, 2].copy()

    @property
    def vector(self) -> np.ndarray:
        """``(x, y, theta)``: the camera-path representation smoothers work on."""
        return np.array([self.params[0, 2], self.params[1, 2], self.theta])

    @property
    def inverse(self) -> "RigidTransform":
        return RigidTransform.from_params(np.linalg.inv(self.params))

    def __matmul__(self, other: Transform) -> Transform:
        product = self.params @ other.params
        if isinstance(other, RigidTransform):
            return RigidTransform.from_params(product)
        return Transform(product)


def wrap_angle(angle):
    """Wrap radians to (-π, π]."""
    wrapped = np.mod(np.asarray(angle, dtype=np.float64) + np.pi, 2 * np.pi) - np.pi
    wrapped = np.where(wrapped == -np.pi, np.pi, wrapped)
    return wrapped if wrapped.ndim else float(wrapped)
