"""What feature backends share: spreading features over the frame, and the scene vote.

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

import numpy as np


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
