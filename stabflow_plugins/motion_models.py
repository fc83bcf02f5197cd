"""Motion models ``translation``, ``similarity``, ``affine`` and ``homography``.

Each picks the matches the clusterer trusts exactly as ``rigid`` does (the paper's β then eq. (8)
clustering, :func:`~stabflow_plugins.rigid.trusted_matches`), fits its own kind of transform to
them robustly, then refits on every match within the residual bound; those matches carry the
estimate and gain trust. Too few of them, or a fit absurd for one frame step, gives a ``weak``
estimate (identity), and a scene cut a ``cut``, as in ``rigid``.
"""

from __future__ import annotations

from typing import ClassVar

import cv2
import numpy as np

from stabflow import (AffineTransform, Clusterer, Matches, Property, SimilarityTransform,
                      Transform, TranslationTransform, hookimpl)
from stabflow.errors import ConfigError
from stabflow.clustered import (INLIER_PROPERTIES, SCREEN_PROPERTIES, ClusteredMotion,
                                fit_weights)

# OpenCV's MAGSAC++ (USAC) where this build has it; estimateAffinePartial2D takes only RANSAC
# or LMedS (OpenCV 4 and 5), so the similarity model always uses RANSAC.
ROBUST = getattr(cv2, "USAC_MAGSAC", cv2.RANSAC)
REFITS = 10  # reweighted least-squares refits on the inliers


class TranslationMotion(ClusteredMotion):
    """A shift only, for cameras that neither roll nor zoom.

    The displacements ``x_t − x_t−1`` are clustered (the paper's second clustering with θ = 0);
    the trust-weighted median of the best cluster's members starts the estimate, and the
    trust-weighted mean displacement of every match within the residual bound ends it.
    """

    name = "translation"
    transform = TranslationTransform
    description = ("Shift only: trust-weighted median of the clustered displacements, then their "
                   "mean over every match within the residual bound.")
    properties = SCREEN_PROPERTIES + INLIER_PROPERTIES
    example = "stages:\n  motion: {name: translation, min_matches: 8}"

    def fit(self, matches: Matches, clusterer: Clusterer):
        members, _, offsets, groups = self.trusted(matches, clusterer, rotation=False)
        weight = fit_weights(matches.trust)
        shift = np.array([_weighted_median(axis, weight[members]) for axis in offsets.T])
        displacement = matches.curr_xy - matches.prev_xy
        used = self.inliers(np.linalg.norm(displacement - shift, axis=1), members)
        shift = np.average(displacement[used], axis=0, weights=weight[used])
        return TranslationTransform(translation=shift), used, groups


class RobustMotion(ClusteredMotion):
    """Base of the models OpenCV fits robustly: the trusted matches go to :meth:`robust` (RANSAC
    or MAGSAC with ``threshold_px``), whose inliers set the residual scale σ (:meth:`sigma`).
    Then ``REFITS`` iteratively reweighted least-squares fits on every match within the
    residual bound, weighted by trust times the Cauchy weight ``1 / (1 + (r/σ)²)``: a match a few
    σ off (a poorly localised keypoint, the edge of a moving object) barely pulls a fit whose
    corners it would otherwise lever. The matches within the bound carry the estimate. A
    linear part scaling any direction by more than ``max_scale_step``, or mirroring, is
    degenerate."""

    min_points: ClassVar[int]  # the fewest matches that determine the transform
    properties = SCREEN_PROPERTIES + (
        Property("threshold_px", float, 3.0,
                 "inlier bound of the robust fit (RANSAC; MAGSAC's upper bound), "
                 "full-resolution pixels", minimum=0.0, exclusive_minimum=True),
        Property("max_scale_step", float, 1.25,
                 "largest scaling of any direction in one frame step before a fit counts as "
                 "degenerate", minimum=1.0, exclusive_minimum=True),
    ) + INLIER_PROPERTIES

    @classmethod
    def check(cls, props: dict, given: frozenset) -> None:
        if props["min_matches"] < cls.min_points:
            raise ConfigError(f"stages.{cls.kind}.min_matches",
                              f"must be >= {cls.min_points} for a {cls.transform.kind} "
                              f"(it takes {cls.min_points} matches to determine one)")

    def fit(self, matches: Matches, clusterer: Clusterer):
        prev, curr, weight = matches.prev_xy, matches.curr_xy, fit_weights(matches.trust)
        members, _, _, groups = self.trusted(matches, clusterer)
        params, inlying = self.robust(prev[members].astype(np.float32),
                                      curr[members].astype(np.float32), self.props["threshold_px"])
        used = np.zeros(len(matches), bool)
        if params is None or not inlying.any():
            return Transform(), used, groups
        transform = Transform(_square(params))
        trusted = members[inlying.ravel().astype(bool)]
        for _ in range(REFITS):
            residuals = transform.residuals(prev, curr)
            sigma = self.sigma(residuals, trusted)
            inliers = residuals <= self.props["inlier_sigmas"] * sigma
            if np.count_nonzero(inliers) < self.min_points:
                break
            used = inliers
            soft = weight[used] / (1.0 + (residuals[used] / sigma) ** 2)  # Cauchy, scale σ
            transform = Transform(self.least_squares(prev[used], curr[used], soft))
        return transform, used, groups

    def degenerate(self, transform: Transform, points: np.ndarray) -> str:
        linear = transform.params[:2, :2] / transform.params[2, 2]
        if np.linalg.det(linear) <= 0:
            return "the fit mirrors the frame"
        low, high = np.linalg.svd(linear, compute_uv=False)[::-1]
        limit = self.props["max_scale_step"]
        if high > limit or low < 1.0 / limit:
            return (f"the fit scales by {low:.3g}-{high:.3g} in one frame step "
                    f"(max_scale_step {limit:g})")
        return ""

    @staticmethod
    def robust(src: np.ndarray, dst: np.ndarray, threshold: float):
        """OpenCV's robust fit: ``(2x3 or 3x3 matrix or None, (N, 1) inlier mask)``."""
        raise NotImplementedError

    @classmethod
    def least_squares(cls, src: np.ndarray, dst: np.ndarray, weight: np.ndarray) -> np.ndarray:
        """The 3x3 matrix of the kind minimising the weighted squared residuals (for a
        homography, those of its linearisation ``x' w = H₁ x``: w is within a few percent of 1
        over a frame step). Points are scaled to unit RMS radius first, for conditioning."""
        scale = np.sqrt(np.mean(np.concatenate([src, dst]) ** 2) * 2) or 1.0
        src, dst = src / scale, dst / scale
        root = np.sqrt(np.concatenate([weight, weight]))
        targets = np.concatenate([dst[:, 0], dst[:, 1]])
        solution = np.linalg.lstsq(cls.design(src, dst) * root[:, None], targets * root,
                                   rcond=None)[0]
        unscale = np.diag([scale, scale, 1.0])
        return unscale @ cls.matrix(solution) @ np.linalg.inv(unscale)

    @staticmethod
    def design(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
        """The rows of the kind's linear system in its unknowns: one per x', then one per y'
        (the targets, in that order)."""
        raise NotImplementedError

    @staticmethod
    def matrix(solution: np.ndarray) -> np.ndarray:
        """The 3x3 matrix of a solution of :meth:`design`'s system."""
        raise NotImplementedError


class SimilarityMotion(RobustMotion):
    """Zoom, rotation and translation: ``x' = s R(θ) x + t`` (OpenCV's
    ``estimateAffinePartial2D``, RANSAC)."""

    name = "similarity"
    transform = SimilarityTransform
    min_points = 2
    description = ("Zoom + rotation + translation: RANSAC (estimateAffinePartial2D) on the "
                   "clustered matches, reweighted least-squares refit on the inliers.")
    example = ("stages:\n  motion: {name: similarity, threshold_px: 3.0, max_scale_step: 1.25}\n"
               "  smoother: gaussian  # kalman smooths x, y and θ only")

    @staticmethod
    def robust(src, dst, threshold):
        return cv2.estimateAffinePartial2D(src, dst, method=cv2.RANSAC,
                                           ransacReprojThreshold=threshold)

    @staticmethod
    def design(src, dst):
        x, y, one, zero = src[:, 0], src[:, 1], np.ones(len(src)), np.zeros(len(src))
        return np.block([[np.column_stack([x, -y, one, zero])],
                         [np.column_stack([y, x, zero, one])]])

    @staticmethod
    def matrix(solution):
        a, b, tx, ty = solution
        return np.array([[a, -b, tx], [b, a, ty], [0.0, 0.0, 1.0]])


class AffineMotion(RobustMotion):
    """Any linear map plus translation: zoom, rotation, aspect and shear (OpenCV's
    ``estimateAffine2D``, MAGSAC++ where available)."""

    name = "affine"
    transform = AffineTransform
    min_points = 3
    description = ("Linear map + translation: MAGSAC++ or RANSAC (estimateAffine2D) on the "
                   "clustered matches, reweighted least-squares refit on the inliers.")
    example = ("stages:\n  motion: {name: affine, threshold_px: 3.0, max_scale_step: 1.25}\n"
               "  smoother: gaussian  # kalman smooths x, y and θ only")

    @staticmethod
    def robust(src, dst, threshold):
        return cv2.estimateAffine2D(src, dst, method=ROBUST, ransacReprojThreshold=threshold)

    @staticmethod
    def design(src, dst):
        points = np.column_stack([src, np.ones(len(src))])
        zeros = np.zeros_like(points)
        return np.block([[points, zeros], [zeros, points]])

    @staticmethod
    def matrix(solution):
        return np.vstack([solution.reshape(2, 3), [0.0, 0.0, 1.0]])


class HomographyMotion(RobustMotion):
    """A projective transform: the picture of a plane (or of any scene, for a camera that only
    turns) seen from a moving camera (OpenCV's ``findHomography``, MAGSAC++ where available).
    Besides the scale bound, a fit whose perspective divisor ``w = 1 + px·x + py·y`` moves by
    more than ``max_perspective`` over the carrying matches is degenerate."""

    name = "homography"
    transform = Transform
    min_points = 4
    description = ("Projective transform: MAGSAC++ or RANSAC (findHomography) on the clustered "
                   "matches, reweighted least-squares refit on the inliers.")
    properties = RobustMotion.properties + (
        Property("max_perspective", float, 0.05,
                 "largest |w - 1| of the perspective divisor w = 1 + px·x + py·y over the "
                 "carrying matches before a fit counts as degenerate", minimum=0.0,
                 exclusive_minimum=True),
    )
    example = ("stages:\n  motion: {name: homography, threshold_px: 3.0, max_perspective: 0.05}\n"
               "  smoother: gaussian  # kalman smooths x, y and θ only")

    def degenerate(self, transform: Transform, points: np.ndarray) -> str:
        params = transform.params / transform.params[2, 2]
        tilt = float(np.abs(points @ params[2, :2]).max(initial=0.0))
        if tilt > self.props["max_perspective"]:
            return (f"the fit's perspective divisor moves by {tilt:.3g} over the matches "
                    f"(max_perspective {self.props['max_perspective']:g})")
        return super().degenerate(transform, points)

    @staticmethod
    def robust(src, dst, threshold):
        return cv2.findHomography(src, dst, ROBUST, threshold)

    @staticmethod
    def design(src, dst):
        points = np.column_stack([src, np.ones(len(src))])
        zeros = np.zeros_like(points)
        return np.block([[points, zeros, -src * dst[:, :1]], [zeros, points, -src * dst[:, 1:]]])

    @staticmethod
    def matrix(solution):
        return np.append(solution, 1.0).reshape(3, 3)


def _weighted_median(values: np.ndarray, weight: np.ndarray) -> float:
    """The value at which the cumulative weight (in value order) first reaches half."""
    order = np.argsort(values)
    cumulative = np.cumsum(weight[order])
    return float(values[order][np.searchsorted(cumulative, cumulative[-1] / 2.0)])


def _square(params: np.ndarray) -> np.ndarray:
    """OpenCV's 2x3 affine matrix (or a 3x3 one) as 3x3."""
    return params if params.shape == (3, 3) else np.vstack([params, [0.0, 0.0, 1.0]])


@hookimpl
def stabflow_register_stages(registry):
    for stage in (TranslationMotion, SimilarityMotion, AffineMotion, HomographyMotion):
        registry.register(stage)
