"""Clusterer ``fuzzy``: k-means centroids with fuzzy memberships, the paper's section III-A."""

from __future__ import annotations

import cv2
import numpy as np

from stabflow import Clusterer, Clustering, Property, hookimpl
from stabflow.errors import NoEffect


_KMEANS_STOP = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_MAX_ITER, 10, 1e-6)


def one_minus_membership(values: np.ndarray, dist2: np.ndarray) -> np.ndarray:
    """Eq. (4) as printed, read ``M(x_i, c_j) = 1 - ||x_i - c_j||²``, negative values 0: a value
    a unit from the centroid (a degree of β, a pixel of translation) is no member."""
    return np.clip(1.0 - dist2, 0.0, None)


def inverse_membership(values: np.ndarray, dist2: np.ndarray) -> np.ndarray:
    """Eq. (4) as printed, read ``M(x_i, c_j) = 1 / ||x_i - c_j||²``, capped at 1: a value within
    a unit of the centroid is a full member, farther its membership falls as 1/d²."""
    membership = np.ones_like(dist2)
    np.divide(1.0, dist2, out=membership, where=dist2 > 1.0)
    return membership


def paper_membership(values: np.ndarray, dist2: np.ndarray) -> np.ndarray:
    """Eq. (4), ``1/d²``, times the median squared distance of the values from their
    (coordinate-wise) median, capped at 1."""
    spread = np.median(((values - np.median(values, axis=0)) ** 2).sum(axis=1))
    membership = np.ones_like(dist2)
    np.divide(spread, dist2, out=membership, where=dist2 > spread)
    return membership


def linear_membership(values: np.ndarray, dist2: np.ndarray) -> np.ndarray:
    """``1 - d² / max d²`` over every value and centroid (the farthest pair gets 0)."""
    largest = dist2.max()
    return 1.0 - dist2 / largest if largest > 0 else np.ones_like(dist2)


MEMBERSHIPS = {"paper": paper_membership, "linear": linear_membership,
               "one-minus": one_minus_membership, "inverse": inverse_membership}
# eq. (6)'s t where the pipeline gives none (the printed readings: half a member)
THRESHOLDS = {"paper": 0.3, "linear": 0.9, "one-minus": 0.5, "inverse": 0.5}
#: The readings of eq. (4) that measure distance in the values' own units (the paper states
#: none): β in ``angle_unit``, translations in pixels of the frame.
IN_UNITS = ("one-minus", "inverse")


def best_cluster(membership: np.ndarray, trust: np.ndarray) -> int:
    """Eq. (5), ``c_best = argmax_c Σ_i M(x_i, c) T_xi``: the cluster whose members, weighted by
    their membership and their trust, weigh most (``membership``: values × clusters)."""
    return int(np.argmax(membership.T @ trust))


def representatives(membership: np.ndarray, best: int, threshold: float) -> np.ndarray:
    """Eq. (6), ``C = {x_i | x_i ∈ x, M(x_i, c_best) ≥ t}``: the values (a bool mask) whose
    membership in the best cluster is at least ``threshold``."""
    return membership[:, best] >= threshold


class FuzzyClusterer(Clusterer):
    """k-means for the centroids, then eq. (4) memberships, eq. (5) best cluster, eq. (6) members.

    Eq. (4) survives in our copy of the paper as ``M(x_i, c_j) = 1 x_i c_j 2``: the operator
    between 1 and the squared distance is lost, and no unit is given. ``membership`` chooses a
    reading:

    - ``one-minus`` and ``inverse``: as printed, ``1 - ||x - c||²`` (at least 0) or
      ``1 / ||x - c||²`` (at most 1), distances in the values' own units: β in ``angle_unit``
      (degrees by default: in radians every β of a frame, a few hundredths apart, would be a
      full member), translations in pixels of the frame; eq. (6)'s t defaults to 0.5;
    - ``paper``: the inverse reading scaled by the data, ``M = min(1, s² / ||x - c||²)`` with
      ``s² = median_i ||x_i - median(x)||²``, the typical squared distance of a value from the
      data's (coordinate-wise) median. A value within s of a centroid is a full member;
      farther, its membership falls as 1/d², and eq. (6) accepts the values within s/√t of the
      best centroid. A cluster's
      memberships do not depend on the other clusters, so a value may belong to several (the
      paper's reason for fuzzy sets when k is too large), and a median is not moved by a few
      outliers.
    - ``linear`` (the default): ``M = 1 - d² / max d²`` over every value and centroid. One far
      value (a mismatched feature) stretches the normaliser: every membership nears 1, the band
      eq. (6) accepts widens to the whole data, and eq. (5) picks the centroid nearest the mean,
      which the outlier drags. The default chain's refit on points (``rigid``) absorbs that,
      and on the benchmark's panning clip with moving objects it measures the camera path more
      closely than ``paper`` does (docs/default-chain.md); ``paper`` makes the paper's own
      estimate (``rigid`` with ``refine: false``) far less often wrong.

    OpenCV's k-means++ (``cv2.kmeans``, ten Lloyd iterations) is reseeded with ``seed`` on every
    call, so equal input gives equal output.
    """

    name = "fuzzy"
    description = "k-means centroids, fuzzy memberships weighted by trust (Veon et al., eqs 4-6)."
    properties = (
        Property("k", int, 4, "number of k-means clusters", minimum=1),
        Property("threshold", float, None,
                 "t of eq. (6): least membership of a representative member (paper: the values "
                 "within s/sqrt(t) of the centroid); null: 0.9 for linear, 0.3 for paper",
                 minimum=0.0, maximum=1.0, nullable=True),
        Property("membership", str, "linear",
                 "reading of eq. (4): paper (1/d² times the values' median squared distance "
                 "from their median, capped at 1), linear (1 - d²/max d²), or as printed, "
                 "in the values' own units: one-minus (1 - d², at least 0) or inverse (1/d², "
                 "at most 1)", choices=tuple(MEMBERSHIPS)),
        Property("angle_unit", str, "degrees",
                 "one-minus and inverse: the unit β (one-dimensional values) is measured in "
                 "(translations are in pixels of the frame)", choices=("degrees", "radians")),
        Property("trust_increment", float, 1.0,
                 "trust a feature gains each time it carries a global estimate", minimum=0.0),
        Property("seed", int, 0, "seed of the k-means initialisation", minimum=0),
    )
    example = "stages:\n  clusterer: {name: fuzzy, k: 4, membership: paper, threshold: 0.3}"

    @classmethod
    def check(cls, props: dict, given: frozenset) -> None:
        if "angle_unit" in given and props["membership"] not in IN_UNITS:
            raise NoEffect(f"stages.{cls.kind}.angle_unit", "only applies to membership: "
                           "one-minus or inverse (the others are scaled by the data)",
                           ("membership",))

    def __init__(self, **props):
        super().__init__(**props)
        self.trust_increment = self.props["trust_increment"]
        self._threshold = self.props["threshold"]
        if self._threshold is None:
            self._threshold = THRESHOLDS[self.props["membership"]]

    def cluster(self, values: np.ndarray, trust: np.ndarray) -> Clustering:
        values, trust = self.prepared(values, trust)
        n, dims = values.shape
        if n == 0:
            return Clustering.empty(dims)

        centroids = self._centroids(values)
        scale = 1.0
        if dims == 1 and self.props["membership"] in IN_UNITS and \
                self.props["angle_unit"] == "degrees":
            scale = np.degrees(1.0)  # β comes in radians
        dist2 = (((values[:, None, :] - centroids[None, :, :]) * scale) ** 2).sum(axis=2)
        membership = MEMBERSHIPS[self.props["membership"]](values, dist2)
        best = best_cluster(membership, trust)
        members = representatives(membership, best, self._threshold)
        return Clustering(members, centroids[best], membership, best)

    def _centroids(self, values: np.ndarray) -> np.ndarray:
        distinct = distinct_rows(values)
        if len(distinct) <= self.props["k"]:
            return distinct  # every distinct value is its own centroid
        cv2.setRNGSeed(self.props["seed"])  # the calling thread's generator
        _, _, centroids = cv2.kmeans(values.astype(np.float32), self.props["k"], None,
                                     _KMEANS_STOP, 1, cv2.KMEANS_PP_CENTERS)
        return centroids.astype(np.float64)


def distinct_rows(values: np.ndarray) -> np.ndarray:
    """The distinct rows of a 2-D array in lexicographic order, as ``np.unique(values, axis=0)``
    gives them, without its detour through a structured dtype (which promotes the row dtype in
    Python, on every call: the clusterer's cost on every frame)."""
    ordered = values[np.lexsort(values.T[::-1])]
    keep = np.ones(len(ordered), dtype=bool)
    keep[1:] = np.any(ordered[1:] != ordered[:-1], axis=1)
    return ordered[keep]


@hookimpl
def stabflow_register_stages(registry):
    registry.register(FuzzyClusterer)
