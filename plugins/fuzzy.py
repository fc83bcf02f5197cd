"""Clusterer ``fuzzy``: k-means centroids with fuzzy memberships, the paper's section III-A."""

from __future__ import annotations

import cv2
import numpy as np

from stabflow import Clusterer, Clustering, Property, hookimpl


_KMEANS_STOP = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_MAX_ITER, 10, 1e-6)


class FuzzyClusterer(Clusterer):
    """k-means for the centroids, then eq. (4) memberships, eq. (5) best cluster, eq. (6) members.

    Eq. (4), ``M = 1 - ||x - c||²``, only lies in [0, 1] once distances are scaled: squared
    distances are divided by the largest squared distance from any value to any centroid, so
    ``M(x, c) = 1 - ||x - c||² / max ||x_i - c_j||²``. The value farthest from a centroid gets 0,
    a value on a centroid gets 1, and the scale adapts to the spread of each frame's data.
    OpenCV's k-means++ (``cv2.kmeans``, ten Lloyd iterations) is reseeded with ``seed`` on every
    call, so equal input gives equal output.
    """

    name = "fuzzy"
    description = "k-means centroids, fuzzy memberships weighted by trust (Veon et al., eqs 4-6)."
    properties = (
        Property("k", int, 4, "number of k-means clusters", minimum=1),
        Property("threshold", float, 0.9,
                 "t of eq. (6): least membership of a representative member", minimum=0.0,
                 maximum=1.0),
        Property("trust_increment", float, 1.0,
                 "trust a feature gains each time it carries a global estimate", minimum=0.0),
        Property("seed", int, 0, "seed of the k-means initialisation", minimum=0),
    )
    example = "stages:\n  clusterer: {name: fuzzy, k: 4, threshold: 0.9}"

    def __init__(self, **props):
        super().__init__(**props)
        self.trust_increment = self.props["trust_increment"]

    def cluster(self, values: np.ndarray, trust: np.ndarray) -> Clustering:
        values = np.asarray(values, dtype=np.float64)
        if values.ndim == 1:
            values = values[:, None]
        trust = np.asarray(trust, dtype=np.float64).reshape(-1)
        n, dims = values.shape
        if n == 0:
            return Clustering(np.zeros(0, bool), np.zeros(dims), np.zeros((0, 1)), 0)

        centroids = self._centroids(values)
        dist2 = ((values[:, None, :] - centroids[None, :, :]) ** 2).sum(axis=2)
        largest = dist2.max()
        membership = 1.0 - dist2 / largest if largest > 0 else np.ones_like(dist2)
        best = int(np.argmax(membership.T @ trust))
        members = membership[:, best] >= self.props["threshold"]
        return Clustering(members, centroids[best], membership, best)

    def _centroids(self, values: np.ndarray) -> np.ndarray:
        distinct = np.unique(values, axis=0)
        if len(distinct) <= self.props["k"]:
            return distinct  # every distinct value is its own centroid
        cv2.setRNGSeed(self.props["seed"])  # the calling thread's generator
        _, _, centroids = cv2.kmeans(values.astype(np.float32), self.props["k"], None,
                                     _KMEANS_STOP, 1, cv2.KMEANS_PP_CENTERS)
        return centroids.astype(np.float64)


@hookimpl
def stabflow_register_stages(registry):
    registry.register(FuzzyClusterer)
