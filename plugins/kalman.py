"""Smoother ``kalman``: the desired camera path from the accumulated one (paper III-C, filterpy).

Strength is in seconds. With N = strength × fps frames, it sets each axis's process noise
against a fixed measurement noise r (the shake: 4 px in x and y, 1° in θ)::

    q = r · (CUTOFF / N)⁶   constant acceleration  (random jerk: the smoother acts on the
    q = r · (CUTOFF / N)⁴   constant velocity      sixth, fourth, resp. second power of
    q = r · (CUTOFF / N)²   constant position      frequency)

Only q / r shapes the desired path. The steady-state smoother then halves the amplitude of
motion at CUTOFF / N radians per frame (a period of 2π/CUTOFF ≈ 1.9 × strength seconds),
exactly as ``gaussian`` with the same strength does (:data:`stabflow.smoothing.CUTOFF`):
slower motion is kept, faster is removed, and the same motion in seconds is smoothed the same at
any frame rate. ``q_x``, ``q_y`` and ``q_theta`` (px² or rad² per frame, against that r) set an
axis's noise directly instead. The default strength gives, at 30 fps, q = 0.001 px² in x and y,
the value tuned on real clips; ``bench/tune_kalman.py`` scores strengths on synthetic paths.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from stabflow import Property, hookimpl
from stabflow.errors import ConfigError
from stabflow.smoothing import CUTOFF, PathSmoother

MODELS = ("zero", "constant-position", "constant-velocity", "constant-acceleration")
AXES = ("x", "y", "theta")
SHAKE = {"x": 16.0, "y": 16.0, "theta": 3e-4}  # r: measurement noise, px² and rad²


def _axis_model(model: str, q: float, r: float):
    """(F, Q, H, P₀) of one axis: position, then velocity and acceleration as the model has
    them, each starting as uncertain as a measurement."""
    from filterpy.common import Q_discrete_white_noise

    order = MODELS.index(model)  # 1: position only, 2: and velocity, 3: and acceleration
    if order == 1:
        return np.ones((1, 1)), np.full((1, 1), q), np.ones((1, 1)), np.full((1, 1), r)
    F = np.array([[1.0, 1.0, 0.5], [0.0, 1.0, 1.0], [0.0, 0.0, 1.0]])[:order, :order]
    H = np.eye(1, order)
    return F, Q_discrete_white_noise(order, dt=1.0, var=q), H, np.eye(order) * r


class KalmanSmoother(PathSmoother):
    """Per-axis Kalman filter on the accumulated pose ``(x, y, θ)``; the filtered state is the
    desired pose. ``zero`` is the paper's fixed camera, ``constant-velocity`` follows pans.

    ``mode: causal`` answers every push at once (lookahead 0); ``mode: rts`` adds filterpy's
    Rauch-Tung-Striebel backward pass, over the whole path (``window: null``, lookahead None:
    ``finish`` returns everything) or, as a fixed-lag smoother, in one pass: every frame is
    smoothed with at least ``window`` future frames. The backward pass runs once per
    ``window // 4`` frames (once per frame would cost more than the rest of the analysis, in
    filterpy's Python loop) and releases that many frames, so the lookahead is
    ``window + window // 4 - 1`` frames, which the runner holds. An unreliable pose has its
    measurement noise multiplied by ``unreliable_scale``, so the filter coasts on its model
    through weak frames.
    """

    lazy_imports = ("filterpy.kalman", "filterpy.common", "scipy.linalg")
    name = "kalman"
    description = "Kalman filter (causal) or RTS smoother on the accumulated camera path."
    components = AXES
    properties = PathSmoother.sharing(
        Property("strength", float, 1.25, "seconds: motion with a period shorter than about "
                 "1.9 × strength is removed, slower motion kept (gaussian's cut-off at the same "
                 "strength); sets q from the frame rate", minimum=0.0, exclusive_minimum=True,
                 maximum=60.0),
        Property("mode", str, "rts", "causal: one pass, live; rts: forward-backward, no lag",
                 choices=("causal", "rts")),
        Property("window", int, None, "rts only: fewest future frames each frame's backward "
                 "pass sees; null: the whole clip (analysed in a first pass)", minimum=1,
                 nullable=True),
        Property("model_x", str, "constant-velocity", "state model of x", choices=MODELS),
        Property("model_y", str, "constant-velocity", "state model of y", choices=MODELS),
        Property("model_theta", str, "constant-velocity", "state model of θ", choices=MODELS),
        Property("q_x", float, None, "expert: process noise of x (px² per frame, against a "
                 "shake of 4 px) instead of strength's", minimum=0.0, nullable=True),
        Property("q_y", float, None, "expert: process noise of y (px² per frame, against a "
                 "shake of 4 px) instead of strength's", minimum=0.0, nullable=True),
        Property("q_theta", float, None, "expert: process noise of θ (rad² per frame, against "
                 "a shake of 1°) instead of strength's", minimum=0.0, nullable=True),
        Property("unreliable_scale", float, 1e4,
                 "measurement noise factor for poses from weak or cut frames", minimum=1.0),
    )
    example = "stages:\n  smoother: {name: kalman, mode: rts, window: 48, strength: 1.5}"

    @classmethod
    def check(cls, props: dict, given: frozenset) -> None:
        super().check(props, given)
        path = f"stages.{cls.kind}"
        if props["window"] is not None and props["mode"] != "rts":
            raise ConfigError(f"{path}.window", "only applies to mode: rts")
        if props["horizon_lock"]:
            for key in ("model_theta", "q_theta"):
                if key in given:
                    raise ConfigError(f"{path}.{key}", "has no effect with horizon_lock: true")
        zero = [axis for axis in AXES if props[f"model_{axis}"] == "zero"]
        for axis in zero:
            if f"q_{axis}" in given:
                raise ConfigError(f"{path}.q_{axis}", f"has no effect with model_{axis}: zero")
        if len(zero) == len(AXES):
            for key in ("strength", "window", "unreliable_scale"):
                if key in given and props[key] is not None:
                    raise ConfigError(f"{path}.{key}", "has no effect when every axis is zero")
        elif "strength" in given and all(props[f"q_{axis}"] is not None
                                         for axis in AXES if axis not in zero):
            raise ConfigError(f"{path}.strength", "has no effect: q_x, q_y and q_theta set "
                              "every filtered axis")

    def prepare(self) -> int | None:
        """The smoothing of the path's axes (``zero`` ones are not filtered: their desired value
        is exactly 0). The filter itself is built at the first pose (:meth:`_new_filter`)."""
        self._axes = [i for i, axis in enumerate(self.transform.components)
                      if self.props[f"model_{axis}"] != "zero"]
        causal = self.props["mode"] == "causal" or not self._axes
        window = self.props["window"]
        self._batch = 1 if causal or window is None else max(1, window // 4)
        self._filter = None
        if self._axes:
            self._R = np.diag([SHAKE[self.transform.components[i]] for i in self._axes])
        self._started = False
        self._means: deque[np.ndarray] = deque()
        self._covariances: deque[np.ndarray] = deque()
        self._lag = 0 if causal else None if window is None else window + self._batch - 1
        return self._lag

    def _q(self, axis: str) -> float:
        """The axis's process noise: its expert override, or strength's (see the module)."""
        if self.props[f"q_{axis}"] is not None:
            return self.props[f"q_{axis}"]
        power = 2 * MODELS.index(self.props[f"model_{axis}"])
        return SHAKE[axis] * (CUTOFF / self.frames(self.props["strength"])) ** power

    def _new_filter(self):
        """filterpy's filter of the filtered axes, each with its model and q. filterpy is
        imported here, at the first pose: it imports all of itself and scipy.stats with it,
        slower than the rest of start-up, so a run opens its input and starts its stages
        first, and a process that never smooths with this stage never imports it."""
        from filterpy.kalman import KalmanFilter
        from scipy.linalg import block_diag

        names = [self.transform.components[i] for i in self._axes]
        blocks = [_axis_model(self.props[f"model_{axis}"], self._q(axis), SHAKE[axis])
                  for axis in names]
        F, Q, H, P0 = (block_diag(*parts) for parts in zip(*blocks))
        kf = KalmanFilter(dim_x=len(F), dim_z=len(self._axes))
        kf.F, kf.Q, kf.H, kf.P = F, Q, H, P0
        return kf

    def smooth(self, pose: np.ndarray, reliable: bool) -> list[np.ndarray]:
        if not self._axes:
            state = kf = None
        else:
            if self._filter is None:
                self._filter = self._new_filter()
            kf = self._filter
            measured = pose[self._axes]
            if not self._started:
                # The first pose is the prior's mean (P₀: as uncertain as a measurement), and
                # only that: updating with it as well would count it twice.
                kf.x = kf.H.T @ measured[:, None]  # velocities and accelerations 0
                self._started = True
            else:
                kf.predict()
                kf.update(measured, R=self._R if reliable else
                          self._R * self.props["unreliable_scale"])
            state = kf.x.copy()
        if self._lag == 0:
            return [self._desired(state)]
        self._means.append(state)
        self._covariances.append(kf.P.copy())
        if self._lag is None or len(self._means) <= self._lag:
            return []
        oldest = self._smoothed()[: self._batch]  # the newest of them has `window` after it
        for _ in oldest:
            self._means.popleft()
            self._covariances.popleft()
        return [self._desired(mean) for mean in oldest]

    def smooth_finish(self) -> list[np.ndarray]:
        if self._lag == 0 or not self._means:
            return []
        desired = [self._desired(mean) for mean in self._smoothed()]
        self._means.clear()
        self._covariances.clear()
        return desired

    def _smoothed(self) -> np.ndarray:
        """The RTS backward pass over the filtered states held."""
        means, _, _, _ = self._filter.rts_smoother(np.array(self._means),
                                                   np.array(self._covariances))
        return means

    def _desired(self, state) -> np.ndarray:
        desired = np.zeros(len(self.transform.components))
        if state is not None:
            desired[self._axes] = (self._filter.H @ state).reshape(-1)
        return desired


@hookimpl
def stabflow_register_stages(registry):
    registry.register(KalmanSmoother)
