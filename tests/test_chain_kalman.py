from fractions import Fraction
from functools import partial

import numpy as np
import pytest

from stabflow.errors import ConfigError
from stabflow.metrics import moving_average
from stabflow.smoothing import CUTOFF
from stabflow.media import VideoStream
from stabflow.stage import Caps
from stabflow_plugins.gaussian import GaussianSmoother
from stabflow_plugins.kalman import KalmanSmoother, end_forecast


def caps(fps=30):
    return Caps(VideoStream(640, 360, Fraction(fps), Fraction(1, fps), "yuv420p"))


def run(smoother, poses, reliable=None, fps=30):
    reliable = np.ones(len(poses), bool) if reliable is None else reliable
    smoother.start(caps(fps))
    desired = []
    for pose, ok in zip(poses, reliable):
        out = smoother.push(pose, bool(ok))
        if smoother.lookahead == 0:
            assert len(out) == 1
        elif smoother.lookahead is None:
            assert out == []
        desired += out
    desired += smoother.finish()
    assert len(desired) == len(poses) and all(d.shape == (3,) for d in desired)
    return np.array(desired)


def shaken_pan(n=200, pan=(2.0, -1.0), seed=0):
    rng = np.random.default_rng(seed)
    intended = np.zeros((n, 3))
    intended[:, :2] = np.arange(n)[:, None] * pan
    return intended, intended + rng.normal(size=(n, 3)) * [4.0, 4.0, np.radians(1.0)]


def rms(a, b):
    return float(np.sqrt(np.mean(np.sum((a - b) ** 2, axis=1))))


@pytest.mark.parametrize("mode", ["causal", "rts"])
def test_zero_model_desires_exactly_nothing(mode):
    _, shaken = shaken_pan()
    smoother = KalmanSmoother(mode=mode, model_x="zero", model_y="zero", model_theta="zero")
    assert not run(smoother, shaken).any()


@pytest.mark.parametrize("mode, tolerance", [("causal", 3.0), ("rts", 1.5)])
def test_constant_velocity_keeps_the_pan_and_removes_the_shake(mode, tolerance):
    intended, shaken = shaken_pan()
    desired = run(KalmanSmoother(mode=mode), shaken)
    skip = 20  # the filter's start-up
    shake = rms(shaken[skip:, :2], intended[skip:, :2])
    error = rms(desired[skip:, :2], intended[skip:, :2])
    assert error < tolerance and error < 0.5 * shake
    roll_shake, roll_error = (np.sqrt(np.mean(x[skip:, 2] ** 2)) for x in (shaken, desired))
    assert roll_error < 0.5 * roll_shake


def test_rts_beats_causal_and_has_no_lag():
    intended, shaken = shaken_pan(seed=1)
    causal = run(KalmanSmoother(mode="causal"), shaken)
    rts = run(KalmanSmoother(mode="rts"), shaken)
    assert rms(rts[:, :2], intended[:, :2]) < rms(causal[:, :2], intended[:, :2])
    lag = np.mean((rts - intended)[:, 0])
    assert abs(lag) < 0.5
    assert KalmanSmoother(mode="causal").lookahead == 0
    assert KalmanSmoother(mode="rts").lookahead is None


def test_constant_position_follows_a_still_camera_offset():
    poses = np.tile([10.0, -5.0, 0.02], (150, 1))
    desired = run(KalmanSmoother(mode="causal", model_x="constant-position",
                                 model_y="constant-position"), poses)
    np.testing.assert_allclose(desired[-1], poses[-1], atol=1e-6)


def test_unreliable_poses_are_mostly_ignored():
    intended, shaken = shaken_pan(n=120, seed=2)
    reliable = np.ones(len(shaken), bool)
    reliable[60:70] = False
    stuck = shaken.copy()
    stuck[60:70] = shaken[59]  # the runner holds the path still through weak frames
    desired = run(KalmanSmoother(mode="causal"), stuck, reliable)
    trusting = run(KalmanSmoother(mode="causal"), stuck)
    assert rms(desired[60:70, :2], intended[60:70, :2]) < rms(trusting[60:70, :2],
                                                              intended[60:70, :2])


def test_roll_through_pi_does_not_jump():
    theta = np.linspace(3.0, 3.3, 50)
    poses = np.column_stack([np.zeros(50), np.zeros(50), np.angle(np.exp(1j * theta))])
    desired = run(KalmanSmoother(mode="rts", q_theta=1e-3), poses)
    steps = np.angle(np.exp(1j * np.diff(desired[:, 2])))
    assert np.abs(steps).max() < 0.05 and np.all(np.abs(desired[:, 2]) <= np.pi)


def test_windowed_rts_is_one_pass_and_matches_the_whole_path_pass():
    intended, shaken = shaken_pan(seed=3)
    windowed_smoother = KalmanSmoother(mode="rts", window=48)
    windowed_smoother.start(caps())
    assert windowed_smoother.lookahead == 48 + 12 - 1  # the backward pass runs every 12 frames
    released, held = 0, []
    for pushed, pose in enumerate(shaken, start=1):
        now = len(windowed_smoother.push(pose))
        assert now in (0, 12)
        # every released frame has at least 48 frames after it; no more than 59 are held
        assert released + now <= pushed - 48 or now == 0
        released += now
        held.append(pushed - released)
    assert max(held) == 59 and released + len(windowed_smoother.finish()) == len(shaken)
    windowed = run(KalmanSmoother(mode="rts", window=48), shaken)
    whole = run(KalmanSmoother(mode="rts"), shaken)
    assert np.abs(windowed - whole).max() < 0.1  # px (and rad); measured 0.08: the same smoothing
    assert rms(windowed[:, :2], intended[:, :2]) < 0.5 * rms(shaken[:, :2], intended[:, :2])


def test_window_with_causal_mode_is_refused_not_ignored():
    with pytest.raises(ConfigError, match=r"stages.smoother.window: only applies to mode: rts"):
        KalmanSmoother(mode="causal", window=10)


def test_an_all_zero_model_needs_no_lookahead():
    assert KalmanSmoother(mode="rts", model_x="zero", model_y="zero",
                          model_theta="zero").lookahead == 0


def test_the_default_strength_is_the_tuned_noise_at_30_fps_and_follows_the_rate():
    smoother = KalmanSmoother()
    smoother.start(caps(30))
    assert smoother._q("x") == pytest.approx(0.001, rel=0.01)  # the value tuned on real clips
    smoother.start(caps(60))  # twice the frames per second: a 16th of the noise per frame
    assert smoother._q("x") == pytest.approx(0.001 / 16, rel=0.01)
    expert = KalmanSmoother(q_x=0.01)
    expert.start(caps(30))
    assert expert._q("x") == 0.01 and expert._q("y") == smoother._q("y") * 16


@pytest.mark.parametrize("model", ["constant-acceleration", "constant-velocity",
                                   "constant-position"])
def test_strength_halves_motion_at_the_same_frequency_as_gaussian(model):
    """The documented mapping: at the same strength, kalman and gaussian both halve the
    amplitude of a sway at CUTOFF / (strength × fps) radians per frame."""
    fps, strength = 30, 1.0
    omega = CUTOFF / (strength * fps)
    t = np.arange(900)
    poses = np.column_stack([10 * np.sin(omega * t), np.zeros((900, 2))])
    middle = slice(300, 600)
    for smoother in (KalmanSmoother(strength=strength, model_x=model),
                     GaussianSmoother(strength=strength)):
        desired = run(smoother, poses, fps=fps)
        gain = np.sqrt(np.mean(desired[middle, 0] ** 2) / np.mean(poses[middle, 0] ** 2))
        assert gain == pytest.approx(0.5, abs=0.02), smoother.name


@pytest.mark.parametrize("window", [None, 48])
@pytest.mark.parametrize("model", ["constant-acceleration", "constant-velocity",
                                   "constant-position"])
def test_a_jolt_on_the_first_frame_weighs_as_much_as_one_on_the_last(model, window):
    """The first pose starts the filter and counts once, like every other measurement: the
    smoothed path is pulled as far toward a jolt on the first frame as toward one on the last."""
    first, last = np.zeros((120, 3)), np.zeros((120, 3))
    first[0, 0] = last[-1, 0] = 10.0
    start = run(KalmanSmoother(window=window, model_x=model), first)[0, 0]
    end = run(KalmanSmoother(window=window, model_x=model), last)[-1, 0]
    assert 0.5 < start < 5.0 and start == pytest.approx(end, rel=0.02)


def test_constant_acceleration_follows_a_slow_sway_that_constant_velocity_lags():
    """A sway of ±40 px over 4 s: constant velocity cuts its turns, most at the clip's ends
    where the smoother sees one side only; constant acceleration bends with them. Under 4 px
    of shake, both remove most of it and constant acceleration stays closer to the sway."""
    n, fps = 150, 30
    t = np.arange(n)
    intended = np.column_stack([40 * np.sin(2 * np.pi * t / (4 * fps)), np.zeros((n, 2))])
    shaken = intended + np.random.default_rng(4).normal(size=(n, 3)) * [4.0, 4.0, 0.0]
    errors = {}
    for model in ("constant-velocity", "constant-acceleration"):
        smoother = partial(KalmanSmoother, strength=0.8, model_x=model, model_y=model)
        clean, desired = run(smoother(), intended), run(smoother(), shaken)
        errors[model] = (rms(clean[-fps:], intended[-fps:]), rms(desired, intended))
        assert errors[model][1] < 0.5 * rms(shaken, intended)
    (velocity_end, velocity), (acceleration_end, acceleration) = errors.values()
    assert velocity_end > 1.0 and acceleration_end < 0.4 * velocity_end
    assert acceleration < 0.9 * velocity


def swaying(n, seed, fps=30):
    """±40 px in x (±20 in y) over 4 s, as the benchmark's swaying clips, and under 4 px of
    i.i.d. shake."""
    phase = 2 * np.pi * np.arange(n) / (4 * fps)
    intended = np.column_stack([40 * np.sin(phase), 20 * (1 - np.cos(phase)), np.zeros(n)])
    return intended, intended + np.random.default_rng(seed).normal(size=(n, 3)) * [4, 4, 0]


def shake_left(desired, intended, fps=30):
    """Per frame, the squared shake an output following ``desired`` shows against the intended
    motion: the error less its 1-second moving average, as the benchmark's jitter measures it
    (a slow drift of the error is no shake)."""
    error = desired - intended
    return np.sum((error - moving_average(error, fps))[:, :2] ** 2, axis=1)


@pytest.mark.parametrize("n, window", [(150, 48), (150, None), (400, 48)])
def test_forecast_ends_follow_a_steady_sway_through_the_clip_s_first_and_last_second(n, window):
    """A straight line carries the sway on past the clip's ends, so the output shakes as it
    misses the sway's turns in the first and last second; the sway's own forecast follows
    them. The fixed-lag smoother holds the start (within its lookahead) and keeps enough of
    the released path for the end, on a clip longer than that hold too."""
    intended, shaken = swaying(n, seed=5)
    second = 30
    left = {}
    for ends in ("straight", "forecast"):
        smoother = KalmanSmoother(strength=0.8, window=window, ends=ends)
        smoother.start(caps())
        desired = []
        for pushed, pose in enumerate(shaken, start=1):
            desired += smoother.push(pose)
            if smoother.lookahead is not None:
                assert pushed - len(desired) <= smoother.lookahead
        shake = shake_left(np.array(desired + smoother.finish()), intended)
        left[ends] = [float(np.sqrt(np.mean(shake[part]))) for part in
                      (slice(0, second), slice(n - second, n), slice(None))]
    (start, end, whole), (forecast_start, forecast_end, forecast_whole) = left.values()
    assert start > 1.0 and end > 1.0
    assert forecast_start < 0.8 * start and forecast_end < 0.5 * end
    assert forecast_whole < 0.75 * whole


@pytest.mark.parametrize("window", [48, None])
def test_forecast_ends_leave_a_path_without_a_steady_course_as_it_was(window):
    """A still camera's shake and a hand-held wander (a random walk of the velocity) have no
    motion that predicts itself: every released pose is the straight ends' own, bit for bit."""
    rng = np.random.default_rng(3)
    still = rng.normal(size=(300, 3)) * [4.0, 4.0, np.radians(1.0)]
    wander = np.cumsum(np.cumsum(rng.normal(size=(300, 3)) * [0.3, 0.3, 1e-4], axis=0), axis=0)
    for path in (still, wander + still):
        straight = run(KalmanSmoother(strength=0.8, window=window), path)
        forecast = run(KalmanSmoother(strength=0.8, window=window, ends="forecast"), path)
        np.testing.assert_array_equal(forecast, straight)


def test_end_forecast_continues_a_sinusoid_and_refuses_noise():
    """On a smoothed sway the forecast goes on along it; on shake alone there is none."""
    t = np.arange(150)
    sway = 40 * np.sin(2 * np.pi * t / 120)
    values, variance = end_forecast(sway, zone=24, r=16.0)
    after = 40 * np.sin(2 * np.pi * (150 + np.arange(len(values))) / 120)
    assert len(values) == 12 and np.abs(values - after).max() < 0.5 and 16.0 <= variance < 24.0
    assert end_forecast(np.random.default_rng(0).normal(size=150) * 4, zone=24, r=16.0) is None


def test_forecast_ends_hold_about_nine_strengths_before_the_first_release():
    smoother = KalmanSmoother(strength=0.8, window=48, ends="forecast")
    smoother.start(caps(30))
    assert smoother.lookahead == 9 * 24
    with pytest.raises(ConfigError, match=r"stages.smoother.ends: only applies to mode: rts"):
        KalmanSmoother(mode="causal", ends="forecast")


def test_settings_without_effect_are_refused():
    zero = {"model_x": "zero", "model_y": "zero", "model_theta": "zero"}
    with pytest.raises(ConfigError, match=r"strength: has no effect when every axis is zero"):
        KalmanSmoother(strength=2.0, **zero)
    with pytest.raises(ConfigError, match=r"strength: has no effect: q_x, q_y and q_theta"):
        KalmanSmoother(strength=2.0, q_x=0.1, q_y=0.1, q_theta=1e-8)
    with pytest.raises(ConfigError, match=r"model_theta: has no effect with horizon_lock"):
        KalmanSmoother(horizon_lock=True, model_theta="constant-position")
    with pytest.raises(ConfigError, match=r"stages.smoother.mode: has no effect with tripod"):
        KalmanSmoother(tripod=True, mode="causal")
    KalmanSmoother(strength=2.0, q_x=0.1)  # strength still sets y and θ


def test_horizon_lock_ahead_adds_to_the_causal_lookahead():
    smoother = KalmanSmoother(mode="causal", horizon_lock=True, reference=10)
    smoother.start(caps())
    assert smoother.lookahead == 10
    _, shaken = shaken_pan(n=40)
    desired = run(KalmanSmoother(mode="causal", horizon_lock=True, reference=10), shaken)
    np.testing.assert_allclose(desired[:, 2], shaken[10, 2], atol=1e-12)


def test_the_papers_kalman_step_on_hand_computed_values():
    """Eqs. (2)-(3) on one axis, constant position, q = 1: the first pose (0) is the prior,
    as uncertain as a measurement (P = r); the next, 2, is predicted (P⁻ = P + q) and
    corrected with gain K = P⁻ / (P⁻ + r): r = 1 gives K = 2/3 and 4/3; r = 3, K = 4/7 and 8/7."""
    path = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0]])
    zero = {"model_y": "zero", "model_theta": "zero"}
    for r, expected in ((1.0, 4 / 3), (3.0, 8 / 7)):
        smoother = KalmanSmoother(mode="causal", model_x="constant-position", q_x=1.0, r_x=r,
                                  **zero)
        assert run(smoother, path)[1, 0] == pytest.approx(expected)


def test_the_zero_state_model_is_a_filter_with_a_zero_state_model_and_a_very_low_q():
    """Section IV's fixed camera, as printed: A = 0, Q a millionth of R. Each desired pose is
    K z with K = Q / (Q + R): a millionth of the measured one, so the camera is held still;
    the zero model (no filter) gives exactly 0."""
    rng = np.random.default_rng(2)
    path = np.cumsum(rng.normal(size=(60, 3)) * [4.0, 4.0, 0.01], axis=0)
    path[0] = 0.0
    models = {f"model_{axis}": "zero-state" for axis in ("x", "y", "theta")}
    desired = run(KalmanSmoother(mode="causal", **models), path)
    np.testing.assert_allclose(desired[1:], path[1:] * (1e-6 / (1 + 1e-6)), rtol=1e-6)
    assert np.abs(desired).max() < 1e-3 * np.abs(path).max()
    rts = run(KalmanSmoother(mode="rts", window=12, **models), path)
    np.testing.assert_allclose(rts, desired, atol=1e-12)  # A = 0: nothing to smooth backwards
