"""Motion model ``rigid``: rotation then translation by fuzzy clustering, eqs (7) and (8), on
the selection every clustered model shares (:mod:`stabflow.clustered`)."""

from __future__ import annotations

import numpy as np

from stabflow import Clusterer, Matches, Property, RigidTransform, hookimpl
from stabflow.clustered import (INLIER_PROPERTIES, SCREEN_PROPERTIES, ClusteredMotion,
                                fit_rigid)
from stabflow.errors import NoEffect


class RigidMotion(ClusteredMotion):
    """The paper's rotation and translation (eq. 7); with ``refine`` (the default) the final
    (θ, dx, dy) is a least-squares refit on the points, not the paper's cluster means.

    1. :func:`trusted_matches`: θ₀ from the best cluster of orientation changes β, then the
       best cluster of eq. (8) offsets.
    2. ``refine: false`` is the paper's estimate: θ = θ₀, translation = the members' mean offset;
       the members carry it.
    3. ``refine: true`` (beyond the paper): SIFT orientations are only good to about a degree
       while keypoint positions are good to a tenth of a pixel, so θ₀ and the median offset only
       start a refit on the points: three least-trimmed-squares steps (a trust-weighted 2-D
       Procrustes fit on the better half of the members; robust while most members are
       background, as when an object's motion merged with the background's cluster), then one
       fit on every match within the residual bound (:meth:`ClusteredMotion.inliers`), which
       carry the estimate. The final θ comes from the points; β only chose them.
    """

    name = "rigid"
    description = ("Rotation + translation (eq. 7) of the matches picked by clustering SIFT-ME β "
                   "and eq. (8) offsets; final θ, dx, dy from a least-squares refit on their "
                   "points (refine: true) or the clusters' means (refine: false).")
    properties = SCREEN_PROPERTIES + (
        Property("refine", bool, True,
                 "true: final θ, dx, dy from a trust-weighted least-squares refit on the chosen "
                 "points (β only picks them); false: the paper's θ (mean β of the best cluster) "
                 "and mean eq. (8) offset"),
    ) + INLIER_PROPERTIES
    example = "stages:\n  motion: {name: rigid, min_matches: 8, cut_fraction: 0.08}"

    @classmethod
    def check(cls, props: dict, given: frozenset) -> None:
        if not props["refine"]:
            for key in ("inlier_sigmas", "min_tolerance_px"):
                if key in given:
                    raise NoEffect(f"stages.{cls.kind}.{key}", "has no effect with refine: false",
                                   ("refine",))

    def fit(self, matches: Matches, clusterer: Clusterer):
        members, theta, offsets, groups = self.trusted(matches, clusterer)
        if self.props["refine"]:
            return (*self._refine(matches, members, theta, offsets), groups)
        used = np.zeros(len(matches), bool)
        used[members] = True
        return RigidTransform(rotation=theta, translation=offsets.mean(axis=0)), used, groups

    def _refine(self, matches, members, theta, offsets):
        """Least-trimmed-squares concentration steps on the members (robust while most of them
        are background), then one trust-weighted fit on every match within the residual bound."""
        prev, curr, trust = matches.prev_xy, matches.curr_xy, matches.trust
        transform = RigidTransform(rotation=theta, translation=np.median(offsets, axis=0))
        for _ in range(3):
            residuals = transform.residuals(prev[members], curr[members])
            core = members[residuals <= np.median(residuals)]
            transform = fit_rigid(prev[core], curr[core], trust[core])
        used = self.inliers(transform.residuals(prev, curr), members)
        if np.count_nonzero(used) >= 2:
            transform = fit_rigid(prev[used], curr[used], trust[used])
        return transform, used


@hookimpl
def stabflow_register_stages(registry):
    registry.register(RigidMotion)
