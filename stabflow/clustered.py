"""What every clustered motion model shares (the paper's III-A and III-B): the screening of cut
and weak frames, the paper's selection of the trusted matches (:func:`trusted_matches`: β
clustered first, then eq. (8) offsets, with the scene vote), and the residual bound that picks
the matches carrying an estimate. ``rigid`` and the models of ``motion_models`` build on
:class:`ClusteredMotion`; a third-party motion model can too.

Points are centre-origin ``(x, y)`` full-resolution pixels (:mod:`stabflow.geometry`).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .features import cell_weights
from .geometry import RigidTransform, Transform
from .properties import Property
from .stage import Clusterer, Matches, MotionEstimate, MotionModel

SCREEN_PROPERTIES = (
    Property("min_matches", int, 8, "fewest matches (and carrying features) for an estimate; "
             "1: the paper, which screens nothing (a frame with no match has no estimate)",
             minimum=1),
    Property("cut_fraction", float, 0.08,
             "below this share of detected features matched, the frame is a scene cut",
             minimum=0.0, maximum=1.0),
    Property("scene_grid", int, 6, "columns of the grid whose cells vote once each when the "
             "camera's cluster is chosen (eq. 5's trust-weighted sum, with each feature's share "
             "of its cell's trust, then the cluster whose fitted motion explains the most "
             "widely spread votes): the motion most of the frame agrees with wins, so a "
             "followed subject does not; 0: eq. 5 as printed (trust alone)", minimum=0),
)
INLIER_PROPERTIES = (
    Property("inlier_sigmas", float, 3.0,
             "residual bound of the final fit, in robust sigmas of the trusted matches' residuals",
             minimum=0.0, exclusive_minimum=True),
    Property("min_tolerance_px", float, 0.5,
             "smallest residual bound of the final fit, full-resolution pixels", minimum=0.0,
             exclusive_minimum=True),
)


class ClusteredMotion(MotionModel):
    """A motion model fitted to the matches the clusterer trusts (the paper's III-A and III-B).

    ``estimate`` screens the frame, then calls :meth:`fit` (the model's own work) and refuses
    a fit carried by fewer than ``min_matches`` matches or one :meth:`degenerate` names.

    Hard frames: fewer than ``min_matches`` matches → ``weak`` (identity); matched/detected below
    ``cut_fraction`` with enough features detected → ``cut`` (identity), but only when the
    previous call had features to match and was not itself a cut: the first frame and the frame
    after a black one have nothing to match, so they are ``weak``. That memory is the only state.
    """

    properties = SCREEN_PROPERTIES + INLIER_PROPERTIES

    def __init__(self, **props):
        super().__init__(**props)
        self._tracks_expected = False  # the last frame had features, and no reset followed it

    def estimate(self, matches: Matches, clusterer: Clusterer) -> MotionEstimate:
        n, min_matches = len(matches), self.props["min_matches"]
        screened = self._screen(matches)
        if screened is not None:
            return screened
        transform, used, groups = self.fit(matches, clusterer)
        agreeing = np.count_nonzero(used)
        if agreeing < min_matches:
            return MotionEstimate.fallback(
                n, "weak", f"{agreeing} of {n} matches agree, fewer than {min_matches}")
        problem = self.degenerate(transform, matches.prev_xy[used])
        if problem:
            return MotionEstimate.fallback(n, "weak", problem)
        return MotionEstimate(self.transform.from_params(transform.params), used,
                              groups=groups)

    def fit(self, matches: Matches, clusterer: Clusterer
            ) -> tuple[Transform, np.ndarray, np.ndarray]:
        """The fitted transform, the (N,) bool mask of matches carrying it and the (N,) int
        clusters of :meth:`trusted`'s :class:`Selection`. ``estimate`` checks the fit as it is
        (a mirror is visible only there), then projects it onto the kind ``transform``."""
        raise NotImplementedError

    def trusted(self, matches: Matches, clusterer: Clusterer,
                rotation: bool = True) -> "Selection":
        """:func:`trusted_matches` with the scene vote: votes are the matches' trust shared per
        cell of ``scene_grid`` (:func:`stabflow.features.cell_weights`) over the frame (the
        stream's, once started; else the matches' extent)."""
        votes = None  # scene_grid 0: the paper's choice, by trust alone
        if self.props["scene_grid"]:
            if self.caps is not None:
                width, height = self.caps.video.width, self.caps.video.height
            else:
                extent = np.abs(matches.curr_xy).max(axis=0) if len(matches) else np.ones(2)
                width, height = 2 * extent + 1
            votes = cell_weights(matches.curr_xy, matches.trust, width, height,
                                 self.props["scene_grid"])
        return trusted_matches(matches, clusterer, self.props["min_matches"], rotation, votes)

    def degenerate(self, transform: Transform, points: np.ndarray) -> str:
        """Why ``transform`` is absurd as one frame step over ``points`` (the carrying matches'
        previous positions), or "" when it is plausible."""
        return ""

    def sigma(self, residuals: np.ndarray, trusted: np.ndarray) -> float:
        """Robust sigma of the residuals: 1.4826 × the median residual of the ``trusted``
        indices, at least ``min_tolerance_px / inlier_sigmas`` (exact data has none)."""
        floor = self.props["min_tolerance_px"] / self.props["inlier_sigmas"]
        return max(1.4826 * float(np.median(residuals[trusted])), floor)

    def inliers(self, residuals: np.ndarray, trusted: np.ndarray) -> np.ndarray:
        """(N,) bool: residuals within ``inlier_sigmas`` robust sigmas (:meth:`sigma`)."""
        return residuals <= self.props["inlier_sigmas"] * self.sigma(residuals, trusted)

    def _screen(self, matches: Matches) -> MotionEstimate | None:
        """The ``cut`` or ``weak`` estimate of a frame too poor to fit, else None."""
        n, detected = len(matches), matches.detected
        min_matches = self.props["min_matches"]
        tracks_expected = self._tracks_expected
        self._tracks_expected = detected >= min_matches
        few_matched = n < self.props["cut_fraction"] * detected
        if tracks_expected and detected >= min_matches and few_matched:
            self._tracks_expected = False  # the features backend is reset at a cut
            return MotionEstimate.fallback(
                n, "cut", f"only {n} of {detected} features matched the previous frame")
        if n < min_matches:
            return MotionEstimate.fallback(n, "weak", f"{n} matches, fewer than {min_matches}")
        return None


class Selection(NamedTuple):
    """The matches :func:`trusted_matches` trusts, and the clusters it saw."""

    members: np.ndarray  # (M,) indices of the representative members
    theta: float  # θ₀, radians
    offsets: np.ndarray  # (M, 2) the members' eq. (8) offsets d_i = x_t,i − R(θ₀) x_t−1,i
    groups: np.ndarray  # (N,) int: each match's cluster in the last clustering, -1 for none


def trusted_matches(matches: Matches, clusterer: Clusterer, min_matches: int,
                    rotation: bool = True, votes: np.ndarray | None = None) -> Selection:
    """The paper's selection (a :class:`Selection`): the representative members, the
    rotation θ₀, the members' eq. (8) offsets and the clusters every match fell in. ``votes``
    (default: the trust) weigh the matches in eq. (5)'s choice of the best cluster.

    A clusterer that chooses on point geometry (:meth:`~stabflow.Clusterer.consensus`, such
    as ``ransac``) replaces both clusterings: its matches are the members.

    1. With ``rotation`` (and orientations), cluster the orientation changes β; θ₀ is the
       circular mean β of the representative members, who go on.
    2. Cluster their eq. (8) offsets (2-D); the best cluster's members are the trusted matches.
       With ``votes`` (the scene vote), a cluster whose rigid motion explains more of the frame
       replaces it (:func:`scene_cluster`). Each of the β members is in the group of its
       offset's nearest centroid; the matches step 1 left out are in none (-1).

    A cluster with fewer than ``min_matches`` members is too tight to trust (it happens at a
    high threshold when θ₀ is off): the step then keeps the previous members.
    """
    prev, curr = matches.prev_xy, matches.curr_xy
    agree = clusterer.consensus(matches)
    if agree is not None:
        return consensus_matches(matches, agree, min_matches, rotation)
    trust = matches.trust if votes is None else votes
    members = np.arange(len(matches))
    theta = 0.0
    beta = matches.sift_me[:, 0]
    if rotation and np.all(np.isfinite(beta)):
        clustering = clusterer.cluster(beta[:, None], trust)
        if np.count_nonzero(clustering.members) >= min_matches:
            members = members[clustering.members]
            theta = float(np.angle(np.exp(1j * beta[members]).mean()))
    offsets = translations(prev[members], curr[members], theta)
    clustering = clusterer.cluster(offsets, trust[members])
    groups = np.full(len(matches), -1)
    if len(members):
        groups[members] = np.argmax(clustering.membership, axis=1)
    chosen = clustering.members
    if votes is not None:
        chosen = scene_cluster(matches, members, clustering, votes, min_matches)
    if np.count_nonzero(chosen) >= min_matches:
        members, offsets = members[chosen], offsets[chosen]
    return Selection(members, theta, offsets, groups)


def consensus_matches(matches: Matches, agree: np.ndarray, min_matches: int, rotation: bool
                       ) -> Selection:
    """:func:`trusted_matches` for a clusterer that chose on point geometry: its ``agree``
    matches (all of them if fewer than ``min_matches`` agree) are the members and group 0, θ₀
    the rotation of a trust-weighted rigid fit to them (0 without ``rotation``)."""
    members = np.flatnonzero(agree)
    if len(members) < min_matches:
        members = np.arange(len(matches))
    groups = np.full(len(matches), -1)
    groups[members] = 0
    prev, curr = matches.prev_xy[members], matches.curr_xy[members]
    theta = fit_rigid(prev, curr, matches.trust[members]).theta if rotation else 0.0
    return Selection(members, theta, translations(prev, curr, theta), groups)


def scene_cluster(matches: Matches, members: np.ndarray, clustering, votes: np.ndarray,
                   min_matches: int) -> np.ndarray:
    """Which of ``members`` to keep: the eq. (6) members of the best cluster, unless another
    cluster's motion explains more of the frame. Each cluster (its values' nearest centroid)
    proposes the rigid motion fitted to its points; a proposal scores the ``votes`` of every
    match it moves to within a pixel-scale bound (its own members' residual spread), so the
    motion most of the frame's regions follow wins over a compact subject's, however tightly
    its offsets cluster (a wrong θ₀ fans the scene's offsets out over several clusters)."""
    prev, curr = matches.prev_xy, matches.curr_xy
    nearest = np.argmax(clustering.membership, axis=1)
    best_score, chosen = -1.0, clustering.members
    for group in range(clustering.membership.shape[1]):
        held = nearest == group
        if np.count_nonzero(held) < min_matches:
            continue
        fit = fit_rigid(prev[members[held]], curr[members[held]], np.ones(np.count_nonzero(held)))
        residuals = fit.residuals(prev, curr)
        bound = max(3.0 * 1.4826 * float(np.median(residuals[members[held]])), 1.0)
        explained = residuals <= bound
        points = curr[explained]
        spread = np.sqrt(((points - points.mean(axis=0)) ** 2).sum(axis=1).mean())
        score = float(votes[explained].sum()) * spread
        if score > best_score:
            best_score = score
            chosen = residuals[members] <= bound
    return chosen


def fit_weights(trust: np.ndarray) -> np.ndarray:
    """Trust as least-squares weights, kept positive so a zero nominal trust still counts."""
    return np.maximum(trust, 1e-9)


def rotate(points: np.ndarray, theta: float) -> np.ndarray:
    """``points`` (N, 2) rotated by ``theta`` about the origin (the frame's centre): the
    rotation of eq. (7), ``[x_t, y_t]ᵀ = [[cos θ, −sin θ], [sin θ, cos θ]] [x_{t−1}, y_{t−1}]ᵀ +
    [dx, dy]ᵀ``, without its translation."""
    c, s = np.cos(theta), np.sin(theta)
    return points @ np.array([[c, s], [-s, c]])


def translations(prev: np.ndarray, curr: np.ndarray, theta: float) -> np.ndarray:
    """Eq. (8), each feature's translation once the rotation θ̂ is known:
    ``[dx̂, dŷ]ᵀ = [x_t, y_t]ᵀ − [[cos θ̂, −sin θ̂], [sin θ̂, cos θ̂]] [x_{t−1}, y_{t−1}]ᵀ``, the
    resultant v = v1 − v2 of the current position and the previous one rotated. (SIFT-ME's
    ρ and α, eq. 1, give a feature's translation before θ̂ is known; eq. 8 replaces them.)"""
    return curr - rotate(prev, theta)


def fit_rigid(src: np.ndarray, dst: np.ndarray, weight: np.ndarray) -> RigidTransform:
    """Weighted least-squares rotation and translation taking ``src`` to ``dst`` (2-D
    Procrustes); weighting by trust keeps a moving object that slipped into the cluster from
    dragging the fit."""
    weight = fit_weights(weight)[:, None]
    weight = weight / weight.sum()
    src_mean, dst_mean = (weight * src).sum(axis=0), (weight * dst).sum(axis=0)
    a, b = (src - src_mean) * weight, dst - dst_mean
    theta = np.arctan2((a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]).sum(), (a * b).sum())
    dx, dy = dst_mean - rotate(src_mean[None], theta)[0]
    return RigidTransform(rotation=theta, translation=(dx, dy))
