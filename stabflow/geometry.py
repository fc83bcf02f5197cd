"""Planar transforms, in the style of scikit-image: ``params`` (3x3), ``inverse``, ``__call__``,
``residuals``, keyword-only constructors.

Convention, stated once for the whole project: points are ``(x, y)`` rows of an ``(N, 2)`` array,
in pixels of the full-resolution frame, x to the right, y down, **origin at the frame centre**.
Angles are radians; a positive angle turns +x towards +y (clockwise on screen). A frame-to-frame
transform maps a point of the previous frame to where it is seen in the current frame.
Centring the origin keeps a pure roll a pure rotation, so the smoother sees roll only in θ.

The five kinds nest: translation ⊂ rigid ⊂ similarity ⊂ affine ⊂ projective (:class:`Transform`).
Each kind is closed under composition and inversion, and names the **components** a camera path
of that kind has: the numbers smoothers work on, one vector per frame (``vector`` and
``from_vector``). They are, in order::

    x, y      translation (px)
    theta     rotation (rad)
    scale     overall scale factor
    aspect    x/y stretch (sqrt of the ratio of the axes' scales), shear: x shear per unit y
    px, py    perspective terms (the bottom row of the matrix, h33 = 1)

so that ``A = scale · R(theta) · [[aspect, shear], [0, 1/aspect]]`` is the linear part.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

COMPONENTS = ("x", "y", "theta", "scale", "aspect", "shear", "px", "py")


class Transform:
    """A projective transform (homography) of the plane: its 3x3 matrix acts on column vectors
    ``(x, y, 1)``. The base of every kind, and the kind of any matrix."""

    kind: ClassVar[str] = "homography"
    components: ClassVar[tuple[str, ...]] = COMPONENTS
    # Where a kind sits in the nesting; composing two kinds gives the more general one.
    generality: ClassVar[int] = 4

    def __init__(self, params: np.ndarray | None = None):
        self.params = np.eye(3) if params is None else np.asarray(params, dtype=np.float64)

    # -- constructing ---------------------------------------------------------------------------

    @classmethod
    def from_params(cls, params: np.ndarray) -> "Transform":
        """The transform of this kind nearest to the 3x3 matrix ``params`` (exactly ``params``
        when it is of this kind): a kind drops the components it does not have."""
        vector = _decompose(np.asarray(params, dtype=np.float64))
        return cls.from_vector(vector[[COMPONENTS.index(c) for c in cls.components]])

    @classmethod
    def from_vector(cls, vector) -> "Transform":
        """From a camera-path sample: values of :attr:`components`, in order."""
        full = dict(zip(COMPONENTS, (0.0, 0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0)))
        full.update(zip(cls.components, np.asarray(vector, dtype=np.float64).reshape(-1)))
        transform = cls.__new__(cls)
        transform.params = _compose(full)
        return transform

    @classmethod
    def contains(cls, params: np.ndarray, tolerance: float = 1e-9) -> bool:
        """Whether the matrix ``params`` is of this kind (up to ``tolerance``)."""
        params = np.asarray(params, dtype=np.float64)
        if not np.all(np.isfinite(params)) or params[2, 2] == 0:
            return False
        params = params / params[2, 2]
        nearest = cls.from_params(params).params
        return bool(np.allclose(nearest, params, rtol=tolerance, atol=tolerance))

    # -- using ----------------------------------------------------------------------------------

    @property
    def vector(self) -> np.ndarray:
        """The values of :attr:`components`: what a smoother smooths."""
        return _decompose(self.params)[[COMPONENTS.index(c) for c in self.components]]

    @property
    def is_affine(self) -> bool:
        return bool(np.allclose(self.params[2], [0.0, 0.0, self.params[2, 2]], atol=1e-12))

    def __call__(self, points: np.ndarray) -> np.ndarray:
        points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        mapped = points @ self.params[:2, :2].T + self.params[:2, 2]
        w = points @ self.params[2, :2] + self.params[2, 2]
        return mapped / w[:, None]

    @property
    def inverse(self) -> "Transform":
        return type(self).from_params(np.linalg.inv(self.params))

    def residuals(self, src: np.ndarray, dst: np.ndarray) -> np.ndarray:
        """Distance from ``self(src)`` to ``dst`` for each point pair."""
        return np.linalg.norm(self(src) - np.asarray(dst, dtype=np.float64).reshape(-1, 2), axis=1)

    def __matmul__(self, other: "Transform") -> "Transform":
        """``a @ b`` applies ``b`` first, then ``a``; the result is of the more general kind."""
        kind = type(self) if self.generality >= other.generality else type(other)
        return kind.from_params(self.params @ other.params)

    def to_pixels(self, width: int, height: int, scale_x: float = 1.0,
                  scale_y: float = 1.0) -> np.ndarray:
        """The 3x3 matrix acting on top-left-origin pixel coordinates of a plane ``scale_x`` by
        ``scale_y`` times the frame size (0.5 for 4:2:0 chroma): for ``cv2.warpPerspective``, or
        its top two rows for ``cv2.warpAffine`` when :attr:`is_affine`."""
        cx, cy = (width - 1) / 2.0, (height - 1) / 2.0
        to_centre = np.array([[1 / scale_x, 0, -cx], [0, 1 / scale_y, -cy], [0, 0, 1]])
        back = np.array([[scale_x, 0, cx * scale_x], [0, scale_y, cy * scale_y], [0, 0, 1]])
        # Chroma samples sit at (i + 0.5) / scale - 0.5 luma positions; the half-pixel terms cancel
        # for scale 1 and are below a chroma sample's precision otherwise.
        return back @ self.params @ to_centre

    def __repr__(self) -> str:
        values = ", ".join(f"{c}={v:.6g}" for c, v in zip(self.components, self.vector))
        return f"{type(self).__name__}({values})"


class AffineTransform(Transform):
    """Linear map plus translation: ``AffineTransform(params=...)`` or by components."""

    kind = "affine"
    components = COMPONENTS[:6]
    generality = 3

    def __init__(self, *, scale: float = 1.0, rotation: float = 0.0, aspect: float = 1.0,
                 shear: float = 0.0, translation=(0.0, 0.0)):
        self.params = _compose({"x": translation[0], "y": translation[1], "theta": rotation,
                                "scale": scale, "aspect": aspect, "shear": shear})


class SimilarityTransform(Transform):
    """Uniform scale, rotation, translation: a zoom on top of rigid motion."""

    kind = "similarity"
    components = COMPONENTS[:4]
    generality = 2

    def __init__(self, *, scale: float = 1.0, rotation: float = 0.0, translation=(0.0, 0.0)):
        self.params = _compose({"x": translation[0], "y": translation[1], "theta": rotation,
                                "scale": scale})

    @property
    def scale(self) -> float:
        return float(np.sqrt(abs(np.linalg.det(self.params[:2, :2]))))


class RigidTransform(Transform):
    """Rotation about the origin followed by translation: eq. (7) of the paper."""

    kind = "rigid"
    components = COMPONENTS[:3]
    generality = 1

    def __init__(self, *, rotation: float = 0.0, translation=(0.0, 0.0)):
        self.params = _compose({"x": translation[0], "y": translation[1], "theta": rotation})

    @property
    def theta(self) -> float:
        return float(np.arctan2(self.params[1, 0], self.params[0, 0]))

    @property
    def translation(self) -> np.ndarray:
        return self.params[:2, 2].copy()


class TranslationTransform(Transform):
    """A shift: the cheapest model, for cameras that do not roll."""

    kind = "translation"
    components = COMPONENTS[:2]
    generality = 0

    def __init__(self, *, translation=(0.0, 0.0)):
        self.params = _compose({"x": translation[0], "y": translation[1]})

    @property
    def translation(self) -> np.ndarray:
        return self.params[:2, 2].copy()


KINDS = {cls.kind: cls for cls in (TranslationTransform, RigidTransform, SimilarityTransform,
                                   AffineTransform, Transform)}


def _compose(values: dict) -> np.ndarray:
    """The 3x3 matrix of component values (missing ones take their identity value)."""
    get = lambda name, default: float(values.get(name, default))  # noqa: E731
    theta, scale, aspect, shear = get("theta", 0), get("scale", 1), get("aspect", 1), get("shear", 0)
    c, s = np.cos(theta), np.sin(theta)
    linear = scale * np.array([[c, -s], [s, c]]) @ np.array([[aspect, shear], [0.0, 1 / aspect]])
    return np.array([[linear[0, 0], linear[0, 1], get("x", 0)],
                     [linear[1, 0], linear[1, 1], get("y", 0)],
                     [get("px", 0), get("py", 0), 1.0]])


def _decompose(params: np.ndarray) -> np.ndarray:
    """Every component's value of a 3x3 matrix (normalised to h33 = 1), in COMPONENTS order:
    the linear part is split as a rotation times an upper-triangular factor (QR)."""
    params = params / params[2, 2]
    linear = params[:2, :2]
    theta = float(np.arctan2(linear[1, 0], linear[0, 0]))
    c, s = np.cos(theta), np.sin(theta)
    upper = np.array([[c, s], [-s, c]]) @ linear  # R(θ)ᵀ A: upper triangular for the QR angle
    u11, u12, u22 = upper[0, 0], upper[0, 1], upper[1, 1]
    scale = float(np.sqrt(abs(u11 * u22)))
    aspect = float(np.sqrt(abs(u11 / u22))) if u22 else 1.0
    shear = float(u12 / scale) if scale else 0.0
    return np.array([params[0, 2], params[1, 2], theta, scale, aspect, shear,
                     params[2, 0], params[2, 1]])


def area_inside(polygon: np.ndarray, width: float, height: float) -> float:
    """Area of the part of a convex ``polygon`` ((N, 2), any orientation) inside the rectangle
    ``[0, width] x [0, height]``: Sutherland-Hodgman clipping, then the shoelace formula. Exact
    when edges coincide with the rectangle's (where OpenCV's intersectConvexConvex can answer 0)."""
    points = [tuple(p) for p in np.asarray(polygon, dtype=np.float64).reshape(-1, 2)]
    for axis, limit, keep_below in ((0, 0.0, False), (0, width, True), (1, 0.0, False),
                                    (1, height, True)):
        inside = (lambda p: p[axis] <= limit) if keep_below else (lambda p: p[axis] >= limit)
        clipped = []
        for i, current in enumerate(points):
            previous = points[i - 1]
            if inside(current) != inside(previous):
                t = (limit - previous[axis]) / (current[axis] - previous[axis])
                clipped.append(tuple(a + t * (b - a) for a, b in zip(previous, current)))
            if inside(current):
                clipped.append(current)
        points = clipped
        if not points:
            return 0.0
    x, y = np.array(points).T
    return float(abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))) / 2.0)


def wrap_angle(angle):
    """Wrap radians to (-π, π]."""
    wrapped = np.mod(np.asarray(angle, dtype=np.float64) + np.pi, 2 * np.pi) - np.pi
    wrapped = np.where(wrapped == -np.pi, np.pi, wrapped)
    return wrapped if wrapped.ndim else float(wrapped)


#: The largest zoom :func:`needed_zoom` gives: a warp needing more needs an infinite one.
MOST_ZOOM = 64.0
#: How far outside the frame (px) a corner's image may fall and count as inside.
INSIDE = 1e-6


def needed_zoom(warps: np.ndarray, width: int, height: int, iterations: int = 40):
    """(N,) the smallest zoom at which each warp (an (N, 3, 3) array of matrices) shows no
    border: the output at p samples the input at ``warp(p / zoom)``, so every output corner
    must land inside the input; infinite where more than :data:`MOST_ZOOM` would be needed
    (a warp that sends the centre outside the frame needs an infinite zoom).

    An affine warp (the rigid, similarity and affine models') maps corner c to
    ``A c / zoom + t``: each corner and axis bounds the zoom from below, so the need is the
    largest bound, worked out at once. The points a projective warp maps inside the frame form
    a convex set around 0 (where the warp maps a point inside), so for those bisection on the
    zoom finds the least one (``iterations`` halvings of [1, :data:`MOST_ZOOM`])."""
    matrices = np.asarray(warps, dtype=np.float64).reshape(-1, 3, 3)
    if not len(matrices):
        return np.ones(0)
    half = np.array([(width - 1) / 2.0, (height - 1) / 2.0])
    corners = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * half
    if np.all(matrices[:, 2] == [0.0, 0.0, 1.0]):
        return _affine_zoom(matrices, corners, half)

    def inside(zoom: np.ndarray) -> np.ndarray:
        points = np.concatenate([corners[None] / zoom[:, None, None],
                                 np.ones((len(zoom), 4, 1))], axis=2)
        mapped = np.einsum("nij,nkj->nki", matrices, points)
        with np.errstate(divide="ignore", invalid="ignore"):
            xy = mapped[..., :2] / mapped[..., 2:]
        ok = (mapped[..., 2] > 0) & np.all(np.abs(xy) <= half + INSIDE, axis=2)
        return ok.all(axis=1)

    low, high = np.ones(len(warps)), np.full(len(warps), MOST_ZOOM)
    done = inside(low)
    reachable = inside(high)
    for _ in range(iterations):
        middle = (low + high) / 2
        fits = inside(middle)
        high = np.where(fits, middle, high)
        low = np.where(fits, low, middle)
    return np.where(done, 1.0, np.where(reachable, high, np.inf))


def _affine_zoom(matrices: np.ndarray, corners: np.ndarray, half: np.ndarray) -> np.ndarray:
    """:func:`needed_zoom` of affine warps: ``|a / zoom + t| <= h`` for each corner's
    ``a = A c`` and axis, with h the half-size and :data:`INSIDE`, holds from
    ``zoom = a / (h - t)`` up where a > 0, and from ``-a / (h + t)`` where a < 0. Each bound
    is raised by a part in 10¹², so that rounding cannot take a corner past it (bisection's
    answer is an upper bound too, within 10⁻¹⁰)."""
    a = np.einsum("nij,kj->nki", matrices[:, :2, :2], corners)  # (N, 4 corners, 2 axes)
    t = matrices[:, None, :2, 2]
    room = np.where(a > 0, half + INSIDE - t, half + INSIDE + t)
    with np.errstate(divide="ignore", invalid="ignore"):
        bound = np.where(a == 0, 1.0, np.abs(a) / room * (1 + 1e-12))
    bound = np.where(room > 0, bound, np.inf)  # the centre itself maps outside on this axis
    zoom = bound.reshape(len(matrices), -1).max(axis=1)
    return np.where(zoom <= 1.0, 1.0, np.where(zoom <= MOST_ZOOM, zoom, np.inf))
