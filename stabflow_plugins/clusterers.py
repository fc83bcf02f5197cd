"""Clusterers ``ransac`` and ``none``: the global motion chosen without the paper's fuzzy sets.

``ransac`` finds the matches that follow the frame's dominant motion from point geometry, with
OpenCV's robust estimators (USAC's by default): a consensus on points needs neither orientations
nor a guess of θ₀, so it suits backends without orientation (``klt``) and is cheaper than
k-means on every frame. ``none`` separates nothing: every match goes to the motion model, whose
robust refit on points is then the only defence against local motion (a baseline, and enough
for scenes without moving objects).
"""

from __future__ import annotations

import cv2
import numpy as np

from stabflow import Clusterer, Clustering, Matches, Property, hookimpl

METHODS = {"usac": cv2.USAC_DEFAULT, "magsac": cv2.USAC_MAGSAC, "ransac": cv2.RANSAC,
           "lmeds": cv2.LMEDS}
PARTIAL = (cv2.RANSAC, cv2.LMEDS)  # the methods estimateAffinePartial2D takes
TRUST_INCREMENT = Property("trust_increment", float, 1.0,
                           "trust a feature gains each time it carries a global estimate",
                           minimum=0.0)


class RansacClusterer(Clusterer):
    """The matches a robust fit on points explains: within ``threshold`` of the frame's width
    of where the fitted motion takes them.

    The fitted motion is an affine map with USAC's estimators (``usac``, ``magsac``: OpenCV
    offers them for ``estimateAffine2D`` only) and a similarity (rotation, translation and a
    uniform scale, ``estimateAffinePartial2D``) with ``ransac`` and ``lmeds``. Either holds as
    much motion as one frame step shows for the translation, rigid and similarity models, and is
    close enough for the homography one; every motion model refits on the chosen matches. For values (``cluster``, which motion
    models call only when a clusterer gives no consensus), the consensus is the value with the
    most trust within three robust sigmas of it, and the values there.
    """

    name = "ransac"
    description = ("The matches a robust fit on points explains (OpenCV's MAGSAC++, USAC, "
                   "RANSAC or LMedS); no orientations needed.")
    properties = (
        Property("method", str, "magsac", "robust estimator: magsac (MAGSAC++, threshold its "
                 "upper bound) or usac (OpenCV's USAC default), fitting an affine map; ransac "
                 "or lmeds, fitting a similarity", choices=tuple(METHODS)),
        Property("threshold", float, 0.005, "inlier bound, as a share of the frame's width "
                 "(the same motion at any resolution)", minimum=0.0, maximum=0.5,
                 exclusive_minimum=True),
        Property("confidence", float, 0.99, "probability that the consensus found is the "
                 "best one (sets the iterations needed)", minimum=0.0, maximum=0.9999,
                 exclusive_minimum=True),
        Property("max_iters", int, 2000, "most random samples drawn", minimum=1),
        TRUST_INCREMENT,
    )
    example = "stages:\n  clusterer: {name: ransac, method: magsac, threshold: 0.005}"

    def __init__(self, **props):
        super().__init__(**props)
        self.trust_increment = self.props["trust_increment"]

    def consensus(self, matches: Matches) -> np.ndarray:
        n = len(matches)
        if n < 3:
            return np.ones(n, bool)
        if self.caps is not None:
            width = self.caps.video.width
        else:  # standalone: the matches' extent
            width = 2 * float(np.abs(matches.curr_xy[:, 0]).max()) + 1
        method = METHODS[self.props["method"]]
        fit = cv2.estimateAffinePartial2D if method in PARTIAL else cv2.estimateAffine2D
        _, inliers = fit(
            matches.prev_xy.astype(np.float32), matches.curr_xy.astype(np.float32),
            method=method,
            ransacReprojThreshold=self.props["threshold"] * width,
            maxIters=self.props["max_iters"], confidence=self.props["confidence"])
        if inliers is None:
            return np.zeros(n, bool)
        return inliers.ravel().astype(bool)

    def cluster(self, values: np.ndarray, trust: np.ndarray) -> Clustering:
        values, trust = self.prepared(values, trust)
        n, dims = values.shape
        if n == 0:
            return Clustering.empty(dims)
        spread = np.linalg.norm(values - np.median(values, axis=0), axis=1)
        tolerance = max(3.0 * 1.4826 * float(np.median(spread)), 1e-9)
        near = np.linalg.norm(values[:, None, :] - values[None, :, :], axis=2) <= tolerance
        centre = int(np.argmax(near @ trust))
        members = near[centre]
        centroid = np.average(values[members], axis=0, weights=np.maximum(trust[members], 1e-9))
        return Clustering(members, centroid, members[:, None].astype(np.float64), 0)


class NoClusterer(Clusterer):
    """Every match is a member: the motion model's robust refit alone separates local motion."""

    name = "none"
    description = ("No clustering: every match goes to the motion model, whose robust refit on "
                   "points alone separates local motion.")
    properties = (TRUST_INCREMENT,)
    example = "stages:\n  clusterer: none"

    def __init__(self, **props):
        super().__init__(**props)
        self.trust_increment = self.props["trust_increment"]

    def consensus(self, matches: Matches) -> np.ndarray:
        return np.ones(len(matches), bool)

    def cluster(self, values: np.ndarray, trust: np.ndarray) -> Clustering:
        values, _ = self.prepared(values, trust)
        n, dims = values.shape
        centroid = values.mean(axis=0) if n else np.zeros(dims)
        return Clustering(np.ones(n, bool), centroid, np.ones((n, 1)), 0)


@hookimpl
def stabflow_register_stages(registry):
    registry.register(RansacClusterer)
    registry.register(NoClusterer)
