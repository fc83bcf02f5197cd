"""Smoother ``l1``: the L1-optimal camera path of Grundmann, Kwatra and Essa, "Auto-directed
video stabilization with robust L1 optimal camera paths" (CVPR 2011).

The desired path P minimises ``w1 |D1 P| + w2 |D2 P| + w3 |D3 P|``, weighted L1 norms of its
first, second and third differences, so it is made of static, constant-velocity and
constant-acceleration segments (the paper's weights: 10, 1, 100), subject to the crop window
staying inside the frame. As in the paper the programme is linear: each difference row is
split into positive and negative slack parts (``D P = e⁺ − e⁻``, minimise the weighted sum of
both), and the inclusion constraint is linearised in the correction δ = P − measured, with the
warped corners' Jacobian about no correction (:meth:`stabflow.smoothing.CropWindow.jacobian`,
for every transform kind; the shared crop step corrects what the linearisation misses). HiGHS
solves it (``scipy.optimize.linprog``). ``max_shift``, ``max_angle`` and ``horizon_lock`` are
bounds on δ.

Units: each component's differences are weighed by how far a unit of it moves the crop
window's corners (1 for x and y, about the window's half diagonal for θ), so a roll and a shift
that move the picture as much cost the same. The weights of the second and third differences
are multiplied by ``strength × fps`` and its square, which makes the cost that of the motion in
seconds: the same motion gives the same path at any frame rate.

Tie-break (not in the paper): an L1 problem has many equally cheap paths (a static segment may
sit anywhere the crop window allows), so a small weight ``w0`` on ``|P − measured|`` picks the
one nearest the measured path. Static segments then sit at the measured path's median rather
than at the edge of the crop budget, and windows agree with the whole-path solution.

Windows: with W = window × fps frames, the path is solved over W + W // 2 frames at a time;
the first W // 2 are released and the next solve starts after them, its differences tied to
the last three frames released, so segments continue across windows. Every released frame has
been solved with at least W future frames (the same time ahead at any frame rate), time and
memory per frame stay bounded, and the lookahead is W + W // 2 - 1 frames.
"""

from __future__ import annotations

from collections import deque
from math import comb
from typing import TYPE_CHECKING

import numpy as np

from stabflow import Property, hookimpl
from stabflow.smoothing import PathSmoother

if TYPE_CHECKING:
    from scipy import sparse

WEIGHTS = (10.0, 1.0, 100.0)  # the paper's w1, w2, w3
TIE_BREAK = 0.3  # w0 of |P − measured| (see above)


def linprog(*args, **kwargs):
    """``scipy.optimize.linprog``, imported at the first solve: every plugin is imported at
    start-up, and scipy.optimize is slow to import for pipelines that never solve an L1 path."""
    from scipy.optimize import linprog as solve

    return solve(*args, **kwargs)


class L1Smoother(PathSmoother):
    """L1-optimal path inside the crop window, solved in overlapping windows (or whole)."""

    lazy_imports = ("scipy.sparse", "scipy.optimize")
    name = "l1"
    description = ("L1-optimal camera path (Grundmann et al. 2011): static, constant-velocity "
                   "and constant-acceleration segments inside the crop window.")
    properties = (
        Property("strength", float, 1 / 30, "seconds: the time scale of the second and third "
                 "differences, whose weights grow with strength × fps and its square (longer "
                 "segments); 1/30 s at 30 fps is the paper's weighting", minimum=0.0,
                 exclusive_minimum=True, maximum=10.0),
        Property("max_crop", float, 0.1, "share of the width and height corrections may cut: "
                 "the path stays where the centred window of (1 − max_crop) times the frame is "
                 "inside it (a compensator zooming by 1 / (1 − max_crop) shows no border)",
                 minimum=0.0, exclusive_minimum=True, maximum=0.5),
        Property("window", float, 3.0, "seconds of future each released frame is solved with "
                 "(at least 4 frames); null: the whole clip at once (analysed in a first pass)",
                 minimum=0.0, exclusive_minimum=True, maximum=60.0, nullable=True),
    )
    example = "stages:\n  smoother: {name: l1, max_crop: 0.1, window: 3.0}"

    def prepare(self) -> int | None:
        identity = self.transform.from_params(np.eye(3)).vector
        reach = self.window.jacobian(self.transform, identity).reshape(4, 2, -1)
        self._scales = np.linalg.norm(reach, axis=1).max(axis=0)  # px per unit, per component
        steps = self.frames(self.props["strength"])
        self._tie_break = TIE_BREAK / steps
        self._weights = [w * steps ** order for order, w in enumerate(WEIGHTS)]
        half = np.tile(self.window.half, len(self.window.corners))
        corners = self.window.corners.reshape(-1)
        self._room = half - corners, half + corners  # of each corner coordinate, both ways
        seconds = self.props["window"]
        window = None if seconds is None else max(4, round(self.frames(seconds)))
        self._span = None if window is None else window + window // 2  # frames per solve
        self._batch = None if window is None else window // 2
        self._poses: deque[np.ndarray] = deque()
        self._jacobians: deque[np.ndarray] = deque()
        self._margins: deque[np.ndarray] = deque()  # (2, 8) per frame, see _tighten
        self._tightened = 0  # the first frames held whose room a solve has tightened
        self._fixed: list[np.ndarray] = []  # the last three poses released, for continuity
        return None if window is None else self._span - 1

    def smooth(self, pose: np.ndarray, reliable: bool) -> list[np.ndarray]:
        self._poses.append(pose)
        self._jacobians.append(self.window.jacobian(self.transform, pose))
        self._margins.append(np.zeros((2, self.window.corners.size)))
        if self._span is None or len(self._poses) < self._span:
            return []
        return self._solve_and_release(self._batch)

    def smooth_finish(self) -> list[np.ndarray]:
        return self._solve_and_release(len(self._poses)) if self._poses else []

    def _solve_and_release(self, count: int) -> list[np.ndarray]:
        """Solve the frames held and release the first ``count``. Each is released from a
        solve after the one that tightened its room (the first window, the last and the whole
        path are solved twice), and the solve tightens the room of those released next."""
        measured, jacobians = np.array(self._poses), np.array(self._jacobians)
        if self._tightened < count:
            self._tighten(range(count), measured, jacobians, self._solve(measured, jacobians))
        desired = self._solve(measured, jacobians)
        following = range(count, min(len(measured), count + (self._batch or 0)))
        self._tighten(following, measured, jacobians, desired)
        for _ in range(count):
            self._poses.popleft()
            self._jacobians.popleft()
            self._margins.popleft()
        self._tightened = len(following)
        self._fixed = (self._fixed + list(desired[:count]))[-3:]
        return list(desired[:count])

    def _tighten(self, frames: range, measured, jacobians, desired) -> None:
        """Where a solution's warped corners lie beyond their linearised position (the
        constraint is linear in δ, the warp is not), narrow those frames' room by as much for
        their next solve: the shared crop step then seldom has to pull a released pose. The
        room at δ = 0 is never all taken, so the programme stays feasible."""
        corners = self.window.corners.reshape(-1)
        for i in frames:
            exact = self.window.warped(self.transform, measured[i], desired[i]).reshape(-1)
            error = exact - (corners + jacobians[i] @ (desired[i] - measured[i]))
            margin = self._margins[i]
            margin[0] = np.minimum(np.maximum(margin[0], error), self._room[0])
            margin[1] = np.minimum(np.maximum(margin[1], -error), self._room[1])

    def _solve(self, measured: np.ndarray, jacobians: np.ndarray) -> np.ndarray:
        """The L1-optimal desired poses of the frames held, given the ones released before.
        Variables: the corrections δ (component-major), then each difference row's positive
        and negative parts (``D P = e⁺ − e⁻``, cost on their sum: the row's absolute value)."""
        from scipy import sparse

        n, size = measured.shape
        fixed = np.array(self._fixed).reshape(-1, size)
        margins = np.array(self._margins)
        blocks = [sparse.identity(size * n)]  # |δ| = |P − measured|: the tie-break
        constants = [np.zeros(size * n)]
        costs = [self._tie_break * np.repeat(self._scales, n)]
        for order, weight in enumerate(self._weights, start=1):
            tied, free = _differences(order, len(fixed), n)
            if free.shape[0]:
                blocks.append(sparse.kron(sparse.identity(size), free))
                constants.append((tied @ fixed + free @ measured).T.reshape(-1))
                costs.append(weight * np.repeat(self._scales, free.shape[0]))
        rows = sum(len(c) for c in constants)
        a_eq = sparse.hstack([sparse.vstack(blocks), -sparse.identity(rows),
                              sparse.identity(rows)])
        b_eq = -np.concatenate(constants)
        inside = self._inclusion(jacobians)
        a_ub = sparse.hstack([sparse.vstack([inside, -inside]),
                              sparse.csr_matrix((2 * inside.shape[0], 2 * rows))])
        b_ub = np.concatenate([(self._room[0] - margins[:, 0]).reshape(-1),
                               (self._room[1] - margins[:, 1]).reshape(-1)])
        low, high = self._correction_bounds(measured, jacobians, margins)
        bounds = np.column_stack([np.concatenate([low.T.reshape(-1), np.zeros(2 * rows)]),
                                  np.concatenate([high.T.reshape(-1), np.full(2 * rows, np.inf)])])
        cost = np.concatenate([np.zeros(size * n)] + costs * 2)
        result = linprog(cost, A_ub=a_ub.tocsc(), b_ub=b_ub, A_eq=a_eq.tocsc(), b_eq=b_eq,
                         bounds=bounds, method="highs")
        if result.status != 0:
            raise RuntimeError(f"the L1 path's linear programme failed: {result.message}")
        return measured + result.x[: size * n].reshape(size, n).T

    def _inclusion(self, jacobians: np.ndarray) -> sparse.csr_matrix:
        """The linearised crop constraint ``-half <= corners + J δ <= half`` of every frame is
        ``inside @ δ <= half − corners`` and ``-inside @ δ <= half + corners``."""
        from scipy import sparse

        n, rows, size = jacobians.shape
        frame, row, component = np.meshgrid(np.arange(n), np.arange(rows), np.arange(size),
                                            indexing="ij")
        return sparse.csr_matrix((jacobians.reshape(-1), ((frame * rows + row).reshape(-1),
                                                          (component * n + frame).reshape(-1))),
                                 shape=(n * rows, size * n))

    def _correction_bounds(self, measured: np.ndarray, jacobians: np.ndarray,
                           margins: np.ndarray):
        """``(n, C)`` lowest and highest δ: ``max_shift`` and ``max_angle``; with horizon_lock,
        θ fixed at the reference's, or as near as the crop window allows with no other
        correction (so the programme stays feasible)."""
        low = np.tile(self.bounds[0], (len(measured), 1))
        high = np.tile(self.bounds[1], (len(measured), 1))
        if self.props["horizon_lock"]:
            theta = self.transform.components.index("theta")
            roll = jacobians[:, :, theta]
            a = np.hstack([roll, -roll])
            b = np.concatenate(self._room) - margins.reshape(len(measured), -1)
            with np.errstate(divide="ignore", invalid="ignore"):
                ratio = b / a
            most = np.where(a > 0, ratio, np.inf).min(axis=1)
            least = np.where(a < 0, ratio, -np.inf).max(axis=1)
            target = np.clip(self.reference[theta] - measured[:, theta],
                             np.maximum(least, low[:, theta]), np.minimum(most, high[:, theta]))
            low[:, theta] = high[:, theta] = target
        return low, high


def _differences(order: int, tied: int, free: int):
    """The ``order``-th differences of ``tied`` known values followed by ``free`` unknowns,
    split into the parts acting on each: the rows that involve an unknown."""
    from scipy import sparse

    length = tied + free
    if length <= order:
        return sparse.csr_matrix((0, tied)), sparse.csr_matrix((0, free))
    coefficients = [(-1) ** (order - j) * comb(order, j) for j in range(order + 1)]
    full = sparse.diags(np.array(coefficients, dtype=np.float64), range(order + 1),
                        shape=(length - order, length)).tocsr()
    full = full[max(0, tied - order):]
    return full[:, :tied], full[:, tied:]


@hookimpl
def stabflow_register_stages(registry):
    registry.register(L1Smoother)
