"""What feature backends share: spreading features over the frame, the scene vote, and the
tracking of described features (:class:`DescribedFeatures`, the base of ``sift`` and ``orb``).

A followed subject (a child, a pet, a drone) is often the best-textured thing in the frame while
the scene behind it is weak (a floor, a lawn, a sky). Keeping the strongest features frame-wide
then measures the subject; two helpers keep the scene in the estimate:

- :func:`spread` picks features with a quota per cell of a grid over the frame, so every region
  that has any texture is represented (used by the feature backends on the proxy);
- :func:`cell_weights` gives each cell of the grid one vote, shared among the features in it, so
  the cluster chosen as the camera's motion is the one most of the frame agrees with, not the
  one with most (or most trusted) features (used by the clustered motion models).

Both work on centre-origin points (the (x, y) convention of :mod:`stabflow.geometry`) and a grid
of ``cells`` columns and as many rows as keep the cells about square.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .properties import Property
from .media import Proxy
from .stage import FeatureBackend, Matches


def grid_rows(width: float, height: float, cells: int) -> int:
    """Rows of a grid of ``cells`` columns whose cells are about square: at least 1."""
    return max(1, round(cells * height / width))


def grid_cells(points: np.ndarray, width: float, height: float, cells: int) -> np.ndarray:
    """(N,) int: the cell of each point in a grid of ``cells`` columns (and
    :func:`grid_rows` rows) over a ``width`` x ``height`` frame."""
    rows = grid_rows(width, height, cells)
    points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    column = np.clip(((points[:, 0] / width) + 0.5) * cells, 0, cells - 1).astype(np.int64)
    row = np.clip(((points[:, 1] / height) + 0.5) * rows, 0, rows - 1).astype(np.int64)
    return row * cells + column


def spread(points: np.ndarray, strength: np.ndarray, width: float, height: float, count: int,
           cells: int) -> np.ndarray:
    """Indices of at most ``count`` of the points, spread over the frame: each cell of the grid
    keeps its strongest up to an equal quota, and what cells with fewer features leave unused goes
    to the strongest of the rest. ``count`` 0 keeps every point; ``cells`` 0 keeps the
    strongest ``count`` frame-wide."""
    strength = np.asarray(strength, dtype=np.float64).reshape(-1)
    order = np.argsort(-strength, kind="stable")
    if count <= 0 or len(order) <= count:
        return order
    if cells <= 0:
        return order[:count]
    cell = grid_cells(points, width, height, cells)[order]
    quota = max(1, count // (cells * grid_rows(width, height, cells)))
    # Rank of each point within its cell, strongest first (order is by strength already).
    sort = np.argsort(cell, kind="stable")
    first = np.searchsorted(cell[sort], cell[sort])
    rank = np.empty(len(order), np.int64)
    rank[sort] = np.arange(len(order)) - first
    chosen = rank < quota
    rest = np.flatnonzero(~chosen)[: max(0, count - int(np.count_nonzero(chosen)))]
    chosen[rest] = True
    return order[chosen][:count]


def cell_weights(points: np.ndarray, trust: np.ndarray, width: float, height: float,
                 cells: int) -> np.ndarray:
    """(N,) weights summing to 1 in every occupied cell: each feature's share of its cell's
    trust. A cluster's weighted membership then counts the cells it holds (trust only decides
    within a cell), so a subject filling a few cells cannot outvote the scene around it however
    many features it has or however long it has been tracked. ``cells`` 0 returns ``trust``."""
    trust = np.maximum(np.asarray(trust, dtype=np.float64).reshape(-1), 1e-9)
    if cells <= 0 or not len(trust):
        return trust
    cell = grid_cells(points, width, height, cells)
    totals = np.bincount(cell, weights=trust)
    return trust / totals[cell]


@dataclass
class Described:
    """One frame's described features: the reference the next frame is matched against.
    ``xy`` in frame coordinates; ``angle`` radians (NaN where the backend has none)."""

    ids: np.ndarray
    xy: np.ndarray
    angle: np.ndarray
    descriptors: np.ndarray
    trust: np.ndarray


def best_matches(distance: np.ndarray, ratio: float, mutual: bool) -> tuple[np.ndarray, np.ndarray]:
    """Indices (rows, columns) of accepted matches in a (current x previous) ``distance``
    matrix: Lowe's ratio test (best < ``ratio`` x second best, in the matrix's own units),
    optionally the mutual check (the best in reverse too), and each column claimed once, by
    its closest row."""
    rows = np.arange(distance.shape[0])
    best = np.argmin(distance, axis=1)
    best_d = distance[rows, best]
    # The second best is the row's minimum once its best is masked: two reductions, cheaper
    # than partitioning every row. A tie for the best fails the test.
    rest = distance.copy()
    rest[rows, best] = np.inf
    keep = best_d < ratio * rest.min(axis=1)
    if mutual:
        keep &= np.argmin(distance, axis=0)[best] == rows
    curr, prev_index = rows[keep], best[keep]
    # Without the mutual check two features may claim one track: the closer one keeps it.
    order = np.argsort(best_d[keep], kind="stable")
    _, first_claim = np.unique(prev_index[order], return_index=True)
    chosen = np.sort(order[first_claim])
    return curr[chosen], prev_index[chosen]


class DescribedFeatures(FeatureBackend):
    """Base of backends that describe keypoints and match descriptors frame to frame, keeping
    track ids and trust. A subclass implements :meth:`detect` (frame-local: keypoints and
    descriptors, returned by :meth:`described`) and :meth:`distances`; matching, ids, trust,
    reset and reward are shared. Each frame's features become the next frame's reference, so
    matching costs one distance matrix per frame."""

    properties = (
        Property("max_features", int, 500, "keypoints kept per frame (0: no cap)", minimum=0),
        Property("ratio", float, 0.75, "Lowe ratio test: best/second-best descriptor distance",
                 minimum=0.0, maximum=1.0, exclusive_minimum=True),
        Property("mutual", bool, True, "keep a match only if it is also the best in reverse"),
        Property("nominal_trust", float, 1.0, "trust of a newly seen feature", minimum=0.0),
        Property("grid", int, 8, "columns of the grid keypoints are spread over (rows keep the "
                 "cells square): each cell keeps its strongest up to an equal share of "
                 "max_features; 0: the strongest frame-wide", minimum=0),
    )
    # The ratio test compares distances as :meth:`distances` gives them; squared ones (SIFT's)
    # compare against ratio².
    squared_distances = False

    def __init__(self, **props):
        super().__init__(**props)
        self._next_id = 0  # ids stay unique over the stage's life, across resets
        self._previous: Described | None = None

    def distances(self, descriptors: np.ndarray, previous: np.ndarray) -> np.ndarray:
        """(current x previous) descriptor distances."""
        raise NotImplementedError

    def described(self, proxy: Proxy, keypoints, descriptors) -> Described:
        """A frame's :class:`Described` from OpenCV keypoints on the proxy and their
        descriptors, at nominal trust (ids are given when matched)."""
        n = len(keypoints)
        if n:
            xy = proxy.to_frame(cv2.KeyPoint_convert(keypoints))
            angle = np.radians(np.array([kp.angle for kp in keypoints]))
            if not self.orientation:
                angle = np.full(n, np.nan)
        else:
            xy, angle = np.empty((0, 2)), np.empty(0)
        return Described(np.empty(n, np.int64), xy, angle, descriptors,
                         np.full(n, self.props["nominal_trust"]))

    def spread_keypoints(self, proxy: Proxy, keypoints) -> list:
        """The keypoints :func:`spread` keeps (by response) over the proxy."""
        if not keypoints:
            return []
        height, width = proxy.image.shape
        xy = cv2.KeyPoint_convert(keypoints) - [(width - 1) / 2.0, (height - 1) / 2.0]
        keep = spread(xy, [kp.response for kp in keypoints], width, height,
                      self.props["max_features"], self.props["grid"])
        return [keypoints[i] for i in keep]

    def reset(self) -> None:
        """A scene cut: the current frame's features restart as new tracks at nominal trust,
        so the next frame already has something to match."""
        if self._previous is not None:
            n = len(self._previous.ids)
            self._previous.ids = np.arange(self._next_id, self._next_id + n)
            self._previous.trust = np.full(n, self.props["nominal_trust"])
            self._next_id += n

    def match(self, proxy: Proxy, detected: Described) -> Matches:
        current, n = detected, len(detected.ids)
        previous, self._previous = self._previous, current
        curr_index, prev_index = self._match(current.descriptors, previous)

        fresh = np.ones(n, bool)
        fresh[curr_index] = False
        new_ids = np.count_nonzero(fresh)
        current.ids[fresh] = np.arange(self._next_id, self._next_id + new_ids)
        self._next_id += int(new_ids)
        if previous is None:
            return Matches.empty(detected=n)
        current.ids[curr_index] = previous.ids[prev_index]
        current.trust[curr_index] = previous.trust[prev_index]
        return Matches(current.ids[curr_index], previous.xy[prev_index], current.xy[curr_index],
                       previous.angle[prev_index], current.angle[curr_index],
                       current.trust[curr_index], n)

    def reward(self, ids: np.ndarray, amount: float) -> None:
        if self._previous is not None and len(ids):
            self._previous.trust[np.isin(self._previous.ids, ids)] += amount

    def _match(self, descriptors: np.ndarray, previous: Described | None):
        empty = np.empty(0, np.int64)
        if (previous is None or descriptors is None or len(descriptors) == 0
                or len(previous.descriptors) < 2):
            return empty, empty
        ratio = self.props["ratio"] ** 2 if self.squared_distances else self.props["ratio"]
        return best_matches(self.distances(descriptors, previous.descriptors), ratio,
                            self.props["mutual"])
