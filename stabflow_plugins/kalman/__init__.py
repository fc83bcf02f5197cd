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

At a clip's first and last frames the backward pass sees one side only, and a constant-velocity
model carries the path on as a straight line: a motion that turns there (a sway) is cut short,
and the output drifts from it in the clip's first and last second. With ``ends: forecast``
each axis's end is carried on instead by the path's own motion, where that has proven
predictable on the clip (:func:`end_forecast`): the way time series are extended by a forecast
before a symmetric filter runs to their ends (as X-13ARIMA-SEATS does for seasonal adjustment).
"""

from __future__ import annotations

from collections import deque
from itertools import islice

import numpy as np

from stabflow import Property, hookimpl
from stabflow.errors import NoEffect
from stabflow.smoothing import CUTOFF, PathSmoother

MODELS = ("zero", "constant-position", "constant-velocity", "constant-acceleration",
          "zero-state")
AXES = ("x", "y", "theta")
SHAKE = {"x": 16.0, "y": 16.0, "theta": 3e-4}  # r: measurement noise, px² and rad²
#: zero-state's process noise where q_* gives none, as a share of r: "a very low value"
#: (section IV), so low that the desired pose is a millionth of the measured one.
ZERO_STATE_Q = 1e-6


def kalman_step(kf, measured: np.ndarray, noise: np.ndarray) -> None:
    """One step of the paper's Kalman filter (section II-C), on filterpy's ``kf``: the state
    update ``x_t = A x_{t-1} + B u_t + w_{t-1}`` (eq. 2, no control input: B u = 0, w ~ N(0, Q))
    predicts, then the output update ``y_t = C x_t + n_t`` (eq. 3, n ~ N(0, R), R = ``noise``)
    corrects it with the ``measured`` accumulated pose."""
    kf.predict()
    kf.update(measured, R=noise)


def _axis_model(model: str, q: float, r: float):
    """(F, Q, H, P₀) of one axis: position, then velocity and acceleration as the model has
    them, each starting as uncertain as a measurement; ``zero-state``: position alone, whose
    state model A is 0 (the paper's fixed camera, section IV)."""
    from .filterpy_kalman import Q_discrete_white_noise

    if model == "zero-state":
        return np.zeros((1, 1)), np.full((1, 1), q), np.ones((1, 1)), np.full((1, 1), r)
    order = MODELS.index(model)  # 1: position only, 2: and velocity, 3: and acceleration
    if order == 1:
        return np.ones((1, 1)), np.full((1, 1), q), np.ones((1, 1)), np.full((1, 1), r)
    F = np.array([[1.0, 1.0, 0.5], [0.0, 1.0, 1.0], [0.0, 0.0, 1.0]])[:order, :order]
    H = np.eye(1, order)
    return F, Q_discrete_white_noise(order, dt=1.0, var=q), H, np.eye(order) * r


# ends: forecast. With Z the smoothing's frames (strength × fps): the last Z frames of the
# smoothed path, where the end bends it, are left out; the forecast model is fitted to the FIT·Z
# frames before them and backtested over the SPAN·Z frames before those, a forecast every STEP
# frames, Z ahead; the path is carried on EXTRA·Z frames past the end.
FIT, SPAN, STEP, EXTRA = 3, 3, 3, 0.5
BETTER = 0.1  # the forecast's backtest error (mean square) at most this share of a line's
WITHIN = 0.5  # ... and of the shake's variance r, while a line's is at least r
UNKNOWN = 1e12  # variance factor of what carries no information (an axis without a forecast)


def _autoregression(values: np.ndarray, steps: int) -> np.ndarray:
    """``steps`` values on from ``values`` by the least-squares fit of
    ``v[t] = c + a₁ v[t−1] + a₂ v[t−2]``: a second-order recurrence continues a line, a steady
    sway (a sinusoid) and a decaying one exactly."""
    design = np.column_stack([np.ones(len(values) - 2), values[1:-1], values[:-2]])
    (c, a1, a2), *_ = np.linalg.lstsq(design, values[2:], rcond=None)
    history = [values[-2], values[-1]]
    for _ in range(steps):
        history.append(c + a1 * history[-1] + a2 * history[-2])
    return np.array(history[2:])


def _line(values: np.ndarray, steps: int, fit: int) -> np.ndarray:
    """``steps`` values on from the straight line fitted to the last ``fit`` of ``values``."""
    t = np.arange(len(values) - fit, len(values), dtype=np.float64)
    slope, offset = np.polyfit(t, values[-fit:], 1)
    return offset + slope * (len(values) + np.arange(steps))


def end_forecast(smoothed: np.ndarray, zone: int, r: float) -> tuple[np.ndarray, float] | None:
    """How one axis of the path goes on past its last frame, if its own motion says so:
    ``(values, variance)`` for the ``EXTRA × zone`` frames after ``smoothed`` (one axis of the
    smoothed path, oldest first; ``zone``: the smoothing's frames), or None.

    The last ``zone`` frames are left out (the end bends them). A second-order autoregression
    fitted to the ``FIT × zone`` frames before them is backtested over the ``SPAN × zone``
    frames before those: from every ``STEP``-th frame it forecasts ``zone`` frames, and so does
    a straight line fitted to the ``zone`` frames before (what a constant-velocity model does).
    The forecast is used only if a line was off by more than a measurement's noise ``r`` (mean
    square), the autoregression by less than ``BETTER`` of the line's error and ``WITHIN`` of
    ``r``: a motion that has kept its course through the clip, such as a steady sway. It then
    forecasts from the end of its fit through the left-out frames and on; the values past the
    end come with the variance of its backtest error plus ``r``, as measurements of the path
    (the real frames there still weigh as they did)."""
    known = smoothed[: len(smoothed) - zone]
    fit, ahead = FIT * zone, zone
    tested = known[-(fit + SPAN * zone + ahead):]
    if len(tested) < fit + ahead + STEP or fit < 3:
        return None
    forecast_errors, line_errors = [], []
    for origin in range(fit, len(tested) - ahead + 1, STEP):
        truth = tested[origin: origin + ahead]
        forecast_errors.append(np.mean((_autoregression(tested[origin - fit: origin], ahead)
                                        - truth) ** 2))
        line_errors.append(np.mean((_line(tested[:origin], ahead, zone) - truth) ** 2))
    forecast_error, line_error = np.mean(forecast_errors), np.mean(line_errors)
    if line_error < r or forecast_error > min(BETTER * line_error, WITHIN * r):
        return None
    extra = max(1, round(EXTRA * zone))
    return _autoregression(known[-fit:], zone + extra)[zone:], float(forecast_error + r)


class KalmanSmoother(PathSmoother):
    """Per-axis Kalman filter on the accumulated pose ``(x, y, θ)``; the filtered state is the
    desired pose. ``zero`` holds an axis at 0 with no filter; ``zero-state`` is the paper's
    fixed camera as printed (section IV: a filter whose state model A is a matrix of zeros,
    with a very low Q, :data:`ZERO_STATE_Q` of R unless ``q_*`` says), which keeps the desired
    pose within a millionth of the measured one from 0; ``constant-velocity`` follows pans.
    ``r_*`` set the measurement noise R of eq. (3).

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

    lazy_imports = ("stabflow_plugins.kalman.filterpy_kalman", "scipy.linalg")
    name = "kalman"
    description = "Kalman filter (causal) or RTS smoother on the accumulated camera path."
    components = AXES
    properties = (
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
        Property("r_x", float, None, "expert: measurement noise R of x (eq. 3, px²); null: "
                 "16, a shake of 4 px (strength's q scales with it)", minimum=0.0,
                 exclusive_minimum=True, nullable=True),
        Property("r_y", float, None, "expert: measurement noise R of y (eq. 3, px²); null: 16",
                 minimum=0.0, exclusive_minimum=True, nullable=True),
        Property("r_theta", float, None, "expert: measurement noise R of θ (eq. 3, rad²); "
                 "null: 3e-4, a shake of 1°", minimum=0.0, exclusive_minimum=True,
                 nullable=True),
        Property("unreliable_scale", float, 1e4,
                 "measurement noise factor for poses from weak or cut frames", minimum=1.0),
        Property("ends", str, "straight", "rts only: how the path goes on past the clip's "
                 "first and last frames. straight: as the state model carries it (constant "
                 "velocity: a straight line, which cuts short a sway turning there); forecast: "
                 "as its own motion does, on each axis and end where that has proven "
                 "predictable on the clip (which takes a clip of at least 5 × strength "
                 "seconds; holds 9 × strength seconds of poses before the first release)",
                 choices=("straight", "forecast")),
    )
    example = "stages:\n  smoother: {name: kalman, mode: rts, window: 48, strength: 1.5}"

    @classmethod
    def check(cls, props: dict, given: frozenset) -> None:
        super().check(props, given)
        path = f"stages.{cls.kind}"
        for key, idle in (("window", None), ("ends", "straight")):
            if props[key] != idle and props["mode"] != "rts":
                raise NoEffect(f"{path}.{key}", "only applies to mode: rts", ("mode",))
        if props["horizon_lock"]:
            for key in ("model_theta", "q_theta"):
                if key in given:
                    raise NoEffect(f"{path}.{key}", "has no effect with horizon_lock: true",
                                   ("horizon_lock",))
        zero = [axis for axis in AXES if props[f"model_{axis}"] == "zero"]
        for axis in zero:
            for key in (f"q_{axis}", f"r_{axis}"):
                if key in given:
                    raise NoEffect(f"{path}.{key}", f"has no effect with model_{axis}: zero",
                                   (f"model_{axis}",))
        models = tuple(f"model_{axis}" for axis in AXES)
        if len(zero) == len(AXES):
            for key in ("strength", "window", "unreliable_scale"):
                if key in given and props[key] is not None:
                    raise NoEffect(f"{path}.{key}", "has no effect when every axis is zero",
                                   models)
        elif "strength" in given and all(props[f"q_{axis}"] is not None or
                                         props[f"model_{axis}"] == "zero-state"
                                         for axis in AXES if axis not in zero):
            raise NoEffect(f"{path}.strength", "has no effect: q_x, q_y and q_theta (or the "
                           "zero-state model) set every filtered axis",
                           tuple(f"q_{axis}" for axis in AXES) + models)

    def prepare(self) -> int | None:
        """The smoothing of the path's axes (``zero`` ones are not filtered: their desired value
        is exactly 0). The filter itself is built at the first pose (:meth:`_new_filter`). With
        ``ends: forecast`` the first poses are held until the start's forecast can be made
        (:meth:`_forecast_start`), which adds to the lookahead."""
        self._axes = [i for i, axis in enumerate(self.transform.components)
                      if self.props[f"model_{axis}"] != "zero"]
        causal = self.props["mode"] == "causal" or not self._axes
        window = self.props["window"]
        self._batch = 1 if causal or window is None else max(1, window // 4)
        self._filter = None
        if self._axes:
            self._R = np.diag([self._r(self.transform.components[i]) for i in self._axes])
        self._started = False
        self._means: deque[np.ndarray] = deque()
        self._covariances: deque[np.ndarray] = deque()
        self._window_lag = 0 if causal else None if window is None else window + self._batch - 1
        self._lag = self._window_lag
        # ends: forecast. Until the start is forecast, every pose's measurement and noise are
        # kept (to filter them again after the forecast); the forecast's own states lead the
        # held ones (`_pseudo` of them) until released; released positions stay in `_history`,
        # as far back as the end's forecast reads.
        self._measurements: list | None = None
        self._pseudo = 0
        if self.props["ends"] == "forecast" and not causal:
            self._zone = max(1, round(self.frames(self.props["strength"])))
            self._measurements = []
            self._hold = (3 + FIT + SPAN) * self._zone
            self._history: deque[np.ndarray] = deque(maxlen=(2 + FIT + SPAN) * self._zone)
            if self._lag is not None:
                self._lag = max(self._lag, self._hold)
        return self._lag

    def _q(self, axis: str) -> float:
        """The axis's process noise: its expert override, or strength's (see the module);
        ``zero-state``'s, :data:`ZERO_STATE_Q` of r."""
        if self.props[f"q_{axis}"] is not None:
            return self.props[f"q_{axis}"]
        if self.props[f"model_{axis}"] == "zero-state":
            return self._r(axis) * ZERO_STATE_Q
        power = 2 * MODELS.index(self.props[f"model_{axis}"])
        return self._r(axis) * (CUTOFF / self.frames(self.props["strength"])) ** power

    def _r(self, axis: str) -> float:
        """The axis's measurement noise R (eq. 3): its override, or the shake's (4 px, 1°)."""
        given = self.props[f"r_{axis}"]
        return SHAKE[axis] if given is None else given

    def _new_filter(self):
        """filterpy's filter of the filtered axes, each with its model and q. filterpy is
        imported here, at the first pose (:mod:`.filterpy_kalman`, slow to import), so a run
        opens its input and starts its stages first, and a process that never smooths with
        this stage never imports it."""
        from scipy.linalg import block_diag

        from .filterpy_kalman import KalmanFilter

        names = [self.transform.components[i] for i in self._axes]
        blocks = [_axis_model(self.props[f"model_{axis}"], self._q(axis), self._r(axis))
                  for axis in names]
        ends = np.cumsum([0] + [len(F) for F, _, _, _ in blocks])
        self._blocks = [slice(first, last) for first, last in zip(ends[:-1], ends[1:])]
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
            noise = self._R if reliable else self._R * self.props["unreliable_scale"]
            if not self._started:
                # The first pose is the prior's mean (P₀: as uncertain as a measurement), and
                # only that: updating with it as well would count it twice.
                kf.x = kf.H.T @ measured[:, None]  # velocities and accelerations 0
                self._started = True
            else:
                kalman_step(kf, measured, noise)
            state = kf.x.copy()
        if self._lag == 0:
            return [self._desired(state)]
        self._means.append(state)
        self._covariances.append(kf.P.copy())
        if self._measurements is not None:
            self._measurements.append((measured, noise))
            if self._window_lag is None or len(self._measurements) < self._hold:
                return []
            self._forecast_start()
        return self._release_due()

    def smooth_finish(self) -> list[np.ndarray]:
        if self._lag == 0 or not self._means:
            return []
        if self._measurements is not None:
            self._forecast_start()
        desired = self._release_due()
        extra = self._forecast_end() if self.props["ends"] == "forecast" else 0
        smoothed = self._smoothed()
        desired += self._release_oldest(smoothed, len(smoothed) - self._pseudo - extra)
        self._means.clear()
        self._covariances.clear()
        return desired

    def _release_due(self) -> list[np.ndarray]:
        """As fixed-lag smoother: while more than the window's lag is held, the oldest batch,
        smoothed over the oldest lag + 1 frames (the newest released has ``window`` after it),
        so that poses held longer (for the start's forecast, or to the end of a short clip)
        are smoothed as they would have been without."""
        released = []
        while self._window_lag is not None and len(self._means) - self._pseudo > \
                self._window_lag:
            oldest = self._smoothed(self._pseudo + self._window_lag + 1)
            released += self._release_oldest(oldest, self._batch)
        return released

    def _release_oldest(self, smoothed: np.ndarray, count: int) -> list[np.ndarray]:
        """The desired poses of the ``count`` oldest frames held (after the start's forecast
        states, dropped with them) from ``smoothed``, no longer held."""
        first = self._pseudo
        oldest = smoothed[first: first + count]
        for _ in range(first + len(oldest)):
            self._means.popleft()
            self._covariances.popleft()
        self._pseudo = 0
        if self.props["ends"] == "forecast":
            self._history.extend(self._positions(oldest))
        return [self._desired(mean) for mean in oldest]

    def _positions(self, states) -> np.ndarray:
        """(N, axes): the filtered axes' positions of ``states``."""
        return np.array([(self._filter.H @ state).reshape(-1) for state in states])

    def _forecasts(self, positions: np.ndarray):
        """Per filtered axis, :func:`end_forecast` of its ``positions`` (oldest first)."""
        return [end_forecast(positions[:, j], self._zone, self._R[j, j])
                for j in range(positions.shape[1])]

    def _carried(self, forecasts, filler: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The frames the forecasts carry the path on, ``(steps, axes)`` values in time order,
        and their measurement noise: a forecast's variance on its axis; on an axis without one,
        ``filler``'s value and no information."""
        steps = max(len(found[0]) for found in forecasts if found is not None)
        values = np.array([found[0] if found is not None else np.full(steps, filler[j])
                           for j, found in enumerate(forecasts)]).T
        variances = [found[1] if found is not None else self._R[j, j] * UNKNOWN
                     for j, found in enumerate(forecasts)]
        return values, np.diag(variances)

    def _filter_on(self, measurements) -> None:
        """Predict and update the filter through ``(measured, noise)`` pairs, holding each
        state."""
        kf = self._filter
        for measured, noise in measurements:
            kalman_step(kf, measured, noise)
            self._means.append(kf.x.copy())
            self._covariances.append(kf.P.copy())

    def _forecast_start(self) -> None:
        """Carry the path on before frame 0 where it has proven predictable (read backwards
        in time): filter again from the forecast's first frame, through the forecast, then
        through every measurement held."""
        measurements, self._measurements = self._measurements, None
        positions = self._positions(self._smoothed())
        forecasts = [None if found is None else (found[0][::-1], found[1])
                     for found in self._forecasts(positions[::-1])]
        if all(found is None for found in forecasts):
            return
        before, noise = self._carried(forecasts, positions[0])
        kf = self._filter = self._new_filter()
        kf.x = kf.H.T @ before[0][:, None]
        for j, found in enumerate(forecasts):
            if found is None:  # no prior there: the axis starts at frame 0, as it did
                block = self._blocks[j]
                kf.P[block, block] *= UNKNOWN
        self._means, self._covariances = deque([kf.x.copy()]), deque([kf.P.copy()])
        self._filter_on([(value, noise) for value in before[1:]] + measurements)
        self._pseudo = len(before)

    def _forecast_end(self) -> int:
        """Carry the path on after its last frame where it has proven predictable: the
        filter goes on through the forecast. Returns how many frames it added."""
        held = self._positions(self._smoothed()[self._pseudo:])
        positions = np.concatenate([np.array(self._history).reshape(-1, held.shape[1]), held])
        forecasts = self._forecasts(positions)
        if all(found is None for found in forecasts):
            return 0
        after, noise = self._carried(forecasts, positions[-1])
        self._filter_on([(value, noise) for value in after])
        return len(after)

    def _smoothed(self, count: int | None = None) -> np.ndarray:
        """The RTS backward pass over the filtered states held (the ``count`` oldest)."""
        means, covariances = (np.array(list(islice(held, count)))
                              for held in (self._means, self._covariances))
        smoothed, _, _, _ = self._filter.rts_smoother(means, covariances)
        return smoothed

    def _desired(self, state) -> np.ndarray:
        desired = np.zeros(len(self.transform.components))
        if state is not None:
            desired[self._axes] = (self._filter.H @ state).reshape(-1)
        return desired


@hookimpl
def stabflow_register_stages(registry):
    registry.register(KalmanSmoother)
