"""Smoother ``kalman``: the desired camera path from the accumulated one (paper III-C, filterpy).

Tuning (``bench/tune_kalman.py`` on synthetic paths, ``bench/run.py`` on the real clips): r is
the shake variance (4 px, 1°) and q/r sets the smoothing. On synthetic paths with i.i.d. shake
(a still camera, a linear pan, a pan that starts and stops, a slow sway; 300 frames, 3 seeds)
the RMS of desired − intended is lowest at q = 0.01 (1.19 px; q = 0.001: 1.52 px, the
start-stop pan deviating 3.1 px). Real handheld shake is slower than i.i.d. noise: on
mountain_pan and park_walk, q = 0.001 halves the output's residual jitter (5.1 → 2.3 px and
5.0 → 1.5 px) against q = 0.01, so the default is q = 0.001. θ: constant-velocity q = 1e-9 →
0.195° (constant-position q = 1e-6: 0.216°). RTS has no lag and wins over causal at every q
(1.19 px against 2.57 px at q = 0.01), so it is the default mode.
"""

from __future__ import annotations

from collections import deque

import numpy as np
from filterpy.common import Q_discrete_white_noise
from filterpy.kalman import KalmanFilter
from scipy.linalg import block_diag

from stabflow import Property, Smoother, hookimpl
from stabflow.errors import ConfigError
from stabflow.geometry import wrap_angle

MODELS = ("zero", "constant-position", "constant-velocity")
AXES = ("x", "y", "theta")


def _axis_model(model: str, q: float, r: float):
    """(F, Q, H, P₀) of one axis; position and velocity start as uncertain as a measurement."""
    if model == "constant-position":
        return np.ones((1, 1)), np.full((1, 1), q), np.ones((1, 1)), np.full((1, 1), r)
    return (np.array([[1.0, 1.0], [0.0, 1.0]]), Q_discrete_white_noise(2, dt=1.0, var=q),
            np.array([[1.0, 0.0]]), np.eye(2) * r)


class KalmanSmoother(Smoother):
    """Per-axis Kalman filter on the accumulated pose ``(x, y, θ)``; the filtered state is the
    desired pose. ``zero`` is the paper's fixed camera, ``constant-velocity`` follows pans.

    ``mode: causal`` answers every push at once (lookahead 0); ``mode: rts`` adds filterpy's
    Rauch-Tung-Striebel backward pass, over the whole path (``window: null``, lookahead None:
    ``finish`` returns everything) or, as a fixed-lag smoother, in one pass: every frame is
    smoothed with at least ``window`` future frames. The backward pass runs once per
    ``window // 4`` frames (one pass per frame cost 6 ms at 1080p, in filterpy's Python loop)
    and releases that many frames, so the lookahead is ``window + window // 4 - 1`` frames, which
    the runner holds. At q = 0.01 a 30-frame window lands within 0.13 px of the whole-path result
    and 60 frames within 0.005; at the default q = 0.001, 45 frames score the same as the whole
    path on the tuning set (``bench/tune_kalman.py``). An unreliable pose has its measurement
    noise multiplied by ``unreliable_scale``, so the filter coasts on its model through weak
    frames. θ is unwrapped against the previous sample so a roll through ±π does not jump.
    """

    name = "kalman"
    description = "Kalman filter (causal) or RTS smoother on the accumulated camera path."
    components = AXES
    properties = (
        Property("mode", str, "rts", "causal: one pass, live; rts: forward-backward, no lag",
                 choices=("causal", "rts")),
        Property("window", int, None, "rts only: fewest future frames each frame's backward "
                 "pass sees; null: the whole clip (analysed in a first pass)", minimum=1,
                 nullable=True),
        Property("model_x", str, "constant-velocity", "state model of x", choices=MODELS),
        Property("model_y", str, "constant-velocity", "state model of y", choices=MODELS),
        Property("model_theta", str, "constant-velocity", "state model of θ", choices=MODELS),
        Property("q_x", float, 0.001, "process noise of x (px², per frame)", minimum=0.0),
        Property("q_y", float, 0.001, "process noise of y (px², per frame)", minimum=0.0),
        Property("q_theta", float, 1e-9, "process noise of θ (rad², per frame)", minimum=0.0),
        Property("r_x", float, 16.0, "measurement noise of x (px²)", minimum=0.0,
                 exclusive_minimum=True),
        Property("r_y", float, 16.0, "measurement noise of y (px²)", minimum=0.0,
                 exclusive_minimum=True),
        Property("r_theta", float, 3e-4, "measurement noise of θ (rad²)", minimum=0.0,
                 exclusive_minimum=True),
        Property("unreliable_scale", float, 1e4,
                 "measurement noise factor for poses from weak or cut frames", minimum=1.0),
    )
    example = "stages:\n  smoother: {name: kalman, mode: rts, model_theta: zero, q_x: 0.01}"

    @classmethod
    def check(cls, props: dict, given: frozenset) -> None:
        path = f"stages.{cls.kind}"
        if props["window"] is not None and props["mode"] != "rts":
            raise ConfigError(f"{path}.window", "only applies to mode: rts")
        zero = [axis for axis in AXES if props[f"model_{axis}"] == "zero"]
        for axis in zero:
            for key in (f"q_{axis}", f"r_{axis}"):
                if key in given:
                    raise ConfigError(f"{path}.{key}", f"has no effect with model_{axis}: zero")
        if len(zero) == len(AXES):
            for key in ("window", "unreliable_scale"):
                if key in given and props[key] is not None:
                    raise ConfigError(f"{path}.{key}", "has no effect when every axis is zero")

    def __init__(self, **props):
        super().__init__(**props)
        # ``zero`` axes are not filtered at all: their desired value is exactly 0.
        self._axes = [i for i, axis in enumerate(AXES) if self.props[f"model_{axis}"] != "zero"]
        causal = self.props["mode"] == "causal" or not self._axes
        window = self.props["window"]
        self._release = 1 if causal or window is None else max(1, window // 4)
        self.lookahead = 0 if causal else None if window is None else window + self._release - 1
        self._filter = None
        if self._axes:
            blocks = [_axis_model(self.props[f"model_{AXES[i]}"], self.props[f"q_{AXES[i]}"],
                                  self.props[f"r_{AXES[i]}"]) for i in self._axes]
            F, Q, H, P0 = (block_diag(*parts) for parts in zip(*blocks))
            self._filter = KalmanFilter(dim_x=len(F), dim_z=len(self._axes))
            self._filter.F, self._filter.Q, self._filter.H, self._filter.P = F, Q, H, P0
            self._R = np.diag([self.props[f"r_{AXES[i]}"] for i in self._axes])
        self._slots = list(range(len(AXES)))  # where the path's components sit in AXES
        self._started = False
        self._previous_theta = 0.0
        self._means: deque[np.ndarray] = deque()
        self._covariances: deque[np.ndarray] = deque()

    def start(self, caps) -> None:
        """A translation path has no θ: its x and y fill their axes, θ stays 0."""
        super().start(caps)
        self._slots = [AXES.index(component) for component in caps.transform.components]

    def push(self, pose: np.ndarray, reliable: bool = True) -> list[np.ndarray]:
        given = np.asarray(pose, dtype=np.float64).reshape(len(self._slots))
        pose = np.zeros(len(AXES))
        pose[self._slots] = given
        pose[2] = self._previous_theta + wrap_angle(pose[2] - self._previous_theta)
        self._previous_theta = pose[2]
        kf = self._filter
        if kf is None:
            state = None
        else:
            measured = pose[self._axes]
            if not self._started:
                kf.x = kf.H.T @ measured[:, None]  # positions from the first pose, velocities 0
                self._started = True
            else:
                kf.predict()
            kf.update(measured, R=self._R if reliable else self._R * self.props["unreliable_scale"])
            state = kf.x.copy()
        if self.lookahead == 0:
            return [self._desired(state)]
        self._means.append(state)
        self._covariances.append(kf.P.copy())
        if self.lookahead is None or len(self._means) <= self.lookahead:
            return []
        oldest = self._smoothed()[: self._release]  # the newest of them has `window` after it
        for _ in oldest:
            self._means.popleft()
            self._covariances.popleft()
        return [self._desired(mean) for mean in oldest]

    def finish(self) -> list[np.ndarray]:
        if self.lookahead == 0 or not self._means:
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
        desired = np.zeros(3)
        if state is not None:
            desired[self._axes] = (self._filter.H @ state).reshape(-1)
        desired[2] = wrap_angle(desired[2])
        return desired[self._slots]


@hookimpl
def stabflow_register_stages(registry):
    registry.register(KalmanSmoother)
