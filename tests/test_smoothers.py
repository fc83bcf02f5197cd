"""The smoothers beside kalman (gaussian, l1) and what every PathSmoother shares, on synthetic
camera paths whose intended motion and shake are known."""

from fractions import Fraction

import numpy as np
import pytest

from stabflow import Pipeline, Property
from stabflow.config import load_pipeline
from stabflow.errors import ConfigError
from stabflow.geometry import RigidTransform, SimilarityTransform, TranslationTransform
from stabflow.smoothing import CropWindow, PathSmoother
from stabflow.media import VideoStream
from stabflow.stage import Caps
from stabflow_plugins.gaussian import GaussianSmoother
from stabflow_plugins.kalman import KalmanSmoother
from stabflow_plugins.l1 import L1Smoother

WIDTH, HEIGHT = 640, 360
SMOOTHERS = {"kalman": KalmanSmoother, "gaussian": GaussianSmoother, "l1": L1Smoother}


def caps(fps=30, transform=RigidTransform):
    return Caps(VideoStream(WIDTH, HEIGHT, Fraction(fps), Fraction(1, fps), "yuv420p"),
                transform)


def run(smoother, poses, reliable=None, fps=30, transform=RigidTransform):
    """Push every pose as the runner does, checking the lookahead is kept; the desired path."""
    smoother.start(caps(fps, transform))
    reliable = np.ones(len(poses), bool) if reliable is None else reliable
    desired = []
    for pushed, (pose, ok) in enumerate(zip(poses, reliable), start=1):
        desired += smoother.push(pose, bool(ok))
        if smoother.lookahead is not None:
            assert pushed - len(desired) <= smoother.lookahead
    desired += smoother.finish()
    assert len(desired) == len(poses)
    return np.array(desired)


def shaken(intended, seed=0, shake=(4.0, 4.0, np.radians(0.5))):
    rng = np.random.default_rng(seed)
    return intended + rng.normal(size=intended.shape) * np.array(shake)[: intended.shape[1]]


def pan(n=300):
    t = np.arange(n, dtype=np.float64)
    return np.column_stack([2.0 * t, -1.0 * t, np.zeros(n)])


def sway(n=300):
    """Slow and large: ±60 px, ±30 px and ±3° over several seconds."""
    t = np.arange(n, dtype=np.float64)
    return np.column_stack([60 * np.sin(t / 40), 30 * np.sin(t / 25),
                            np.radians(3) * np.sin(t / 60)])


def jitter(path):
    """RMS of the second difference of x and y (px per frame²): what shake adds."""
    return float(np.sqrt(np.mean(np.sum(np.diff(path[:, :2], 2, axis=0) ** 2, axis=1))))


def rms(a, b):
    return float(np.sqrt(np.mean(np.sum((a[:, :2] - b[:, :2]) ** 2, axis=1))))


def inside(desired, path, crop, transform=RigidTransform, size=(WIDTH, HEIGHT)):
    """Every frame's warp maps the crop window's corners inside the frame, checked as the
    compensator samples (not with the smoothers' own helper): the outermost pixel centres of
    the output, zoomed by 1 / (1 - crop), must land within the input's."""
    half = (np.array(size) - 1) / 2
    corners = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * half * (1 - crop)
    for pose, wanted in zip(path, desired):
        warp = transform.from_vector(pose) @ transform.from_vector(wanted).inverse
        if np.any(np.abs(warp(corners)) > half + 1e-9):
            return False
    return True


# -- shake removed, intended motion kept ------------------------------------------------------


@pytest.mark.parametrize("name, intended, factor, tolerance", [
    ("gaussian", pan(), 50, 2.0),    # px RMS from the intended path; the shake is 5.7
    ("gaussian", sway(), 50, 2.0),
    ("l1", pan(), 200, 8.0),         # l1 may use its crop budget (32 x 18 px) to move less
    ("l1", sway(), 100, 18.0),
])
def test_shake_jitter_is_removed_and_the_intended_path_kept(name, intended, factor, tolerance):
    measured = shaken(intended)
    desired = run(SMOOTHERS[name](), measured)
    assert jitter(desired) < jitter(measured) / factor
    assert rms(desired, intended) < tolerance


def test_l1_holds_a_still_camera_exactly_still():
    still = run(L1Smoother(), shaken(np.zeros((400, 3)), seed=1))
    assert np.abs(np.diff(still, axis=0)).max() < 1e-6
    # the whole path of a camera still for 150 frames, then panning: a static segment, exactly,
    # until the path sets off to meet the pan
    intended = np.concatenate([np.zeros((150, 3)), pan(150)])
    desired = run(L1Smoother(window=None), shaken(intended, seed=1))
    assert np.abs(np.diff(desired[:120], axis=0)).max() < 1e-6
    assert rms(desired[200:], intended[200:]) < 8.0


def test_windowed_l1_matches_the_whole_path_with_bounded_work_per_frame(monkeypatch):
    import stabflow_plugins.l1 as l1

    sizes = []
    solve = l1.linprog

    def recording(cost, **kwargs):
        sizes.append(len(cost))
        return solve(cost, **kwargs)

    n = 2000
    measured = shaken(sway(n)[:, :2], seed=2)
    whole = run(L1Smoother(window=None), measured, transform=TranslationTransform)
    monkeypatch.setattr(l1, "linprog", recording)
    windowed = run(L1Smoother(), measured, transform=TranslationTransform)
    # a few px of a 32 x 18 px crop budget: the same segments, placed nearly alike
    assert rms(windowed, whole) < 1.5 and np.abs(windowed - whole).max() < 4.0
    steady = sizes[2]  # after the first window's two solves, which have no frames before them
    assert len(sizes) > 30 and all(size <= steady for size in sizes)


# -- the crop window ------------------------------------------------------------------------


@pytest.mark.parametrize("name", SMOOTHERS)
def test_every_correction_keeps_the_crop_window_inside_the_frame(name):
    measured = shaken(sway(), seed=3, shake=(12.0, 12.0, np.radians(1.5)))
    cropped = run(SMOOTHERS[name](max_crop=0.05), measured)
    assert inside(cropped, measured, 0.05)
    if name != "l1":  # (l1 is never unlimited) the limit bit: without it, borders would show
        free = run(SMOOTHERS[name](), measured)
        assert not inside(free, measured, 0.05)
        assert np.abs(cropped - measured).max() < np.abs(free - measured).max()


def test_the_crop_window_holds_for_a_path_with_zoom():
    t = np.arange(200, dtype=np.float64)
    intended = np.column_stack([sway(200)[:, :3], 1 + 0.05 * np.sin(t / 30)])
    measured = shaken(intended, seed=4, shake=(10.0, 10.0, np.radians(1.0), 0.01))
    for smoother in (GaussianSmoother(max_crop=0.08), L1Smoother(max_crop=0.08)):
        desired = run(smoother, measured, transform=SimilarityTransform)
        assert inside(desired, measured, 0.08, SimilarityTransform), smoother.name


@pytest.mark.parametrize("smoother", [{"name": "l1"}, {"name": "l1", "window": None},
                                      {"name": "gaussian", "max_crop": 0.1}])
def test_a_pipeline_keeps_every_frame_inside_the_smoothers_crop_window(clip, tmp_path, smoother):
    summary = Pipeline.from_dict({"stages": {"smoother": smoother}}).run(clip, tmp_path / "o.mp4")
    assert summary.frames == 24 and summary.desired.shape == (24, 3)
    assert inside(summary.desired, summary.path, 0.1, size=(160, 120))


@pytest.mark.parametrize("name", SMOOTHERS)
def test_auto_crop_gives_calm_passages_a_smaller_window_and_violent_ones_more(name):
    """Ten calm seconds (1 px of shake), then ten violent ones (12 px, 1.5°): with auto_crop
    every frame stays inside max_crop's window, the calm half inside a much smaller one."""
    calm = shaken(pan(300), seed=5, shake=(1.0, 1.0, np.radians(0.05)))
    violent = shaken(pan(600)[300:], seed=6, shake=(12.0, 12.0, np.radians(1.5)))
    measured = np.vstack([calm, violent])
    desired = run(SMOOTHERS[name](max_crop=0.15, auto_crop=0.12), measured)
    assert inside(desired, measured, 0.15)
    # The window follows the passage: the calm half's corrections (after the first second, where
    # a pan starts the smoothing, and 5 s before the violent half) fit a 2.5 % window; the
    # violent half's need more than 5 %.
    assert inside(desired[30:140], measured[30:140], 0.025)
    assert not inside(desired[300:], measured[300:], 0.05)
    fixed = run(SMOOTHERS[name](max_crop=0.15), measured)
    assert np.abs(desired[:140] - measured[:140]).max() <= \
        np.abs(fixed[:140] - measured[:140]).max() + 1e-9


def test_auto_crop_budget_between_floor_and_ceiling():
    from stabflow.smoothing import CropBudget

    still = np.zeros((200, 3))
    budget = CropBudget(RigidTransform, WIDTH, HEIGHT, 0.1, 0.12, 30.0)
    for pose in still:
        budget.push(pose)
    assert budget.budgets(final=True) == [CropBudget.FLOOR] * 200
    wild = shaken(np.zeros((200, 3)), seed=2, shake=(60.0, 60.0, np.radians(5)))
    budget = CropBudget(RigidTransform, WIDTH, HEIGHT, 0.1, 0.12, 30.0)
    released = []
    for pose in wild:
        budget.push(pose)
        released += budget.budgets()
    assert len(released) < 200 - budget.span  # each waits for span + the kernel's reach
    released += budget.budgets(final=True)
    assert released == [0.1] * 200


def test_auto_crop_needs_max_crop():
    for cls in SMOOTHERS.values():
        if cls is L1Smoother:  # l1 always has a crop window
            continue
        with pytest.raises(ConfigError, match=r"stages.smoother.auto_crop: needs max_crop"):
            cls(auto_crop=0.12)


def test_smoothers_tell_the_runner_their_crop():
    assert GaussianSmoother(max_crop=0.1).crop == 0.1 and KalmanSmoother().crop is None
    assert L1Smoother().crop == 0.1  # l1 always works inside a crop window


def test_fit_pulls_the_desired_pose_toward_the_measured_one_only_as_far_as_needed():
    window = CropWindow(WIDTH, HEIGHT, 0.1)
    measured, desired = np.array([100.0, 50.0, 0.02]), np.array([160.0, 50.0, 0.02])
    fitted = window.fit(RigidTransform, measured, desired)
    assert fitted[0] == pytest.approx(100 + 31.95, abs=1e-6)  # 10% of 639 px between centres
    assert window.holds(RigidTransform, measured, fitted)
    small = measured + [1.0, 1.0, 0.001]
    assert window.fit(RigidTransform, measured, small) is small  # inside: left alone


# -- the shared properties ----------------------------------------------------------------------


@pytest.mark.parametrize("name", SMOOTHERS)
def test_blend_zero_returns_the_measured_path(name):
    measured = shaken(sway(100))
    desired = run(SMOOTHERS[name](blend=0.0), measured)
    np.testing.assert_allclose(desired, measured, atol=1e-12)


@pytest.mark.parametrize("name", SMOOTHERS)
def test_blend_is_a_share_of_the_correction(name):
    measured = shaken(pan(100))
    full = run(SMOOTHERS[name](), measured)
    half = run(SMOOTHERS[name](blend=0.5), measured)
    # up to the crop step's pull on l1's full correction, where its linearised constraint
    # let the path graze the crop window's edge
    np.testing.assert_allclose(half - measured, (full - measured) / 2, atol=0.05)


@pytest.mark.parametrize("name", SMOOTHERS)
def test_max_shift_and_max_angle_cap_the_correction(name):
    measured = shaken(sway(), shake=(8.0, 8.0, np.radians(1.0)))
    desired = run(SMOOTHERS[name](max_shift=3.0, max_angle=0.25), measured)
    correction = desired - measured
    assert np.abs(correction[:, :2]).max() <= 3.0 + 1e-9
    assert np.degrees(np.abs(correction[:, 2])).max() <= 0.25 + 1e-9
    assert np.abs(correction[:, :2]).max() > 2.9  # the cap was reached


@pytest.mark.parametrize("name", SMOOTHERS)
def test_tripod_holds_the_reference_frames_pose(name):
    measured = shaken(np.zeros((80, 3)), seed=5)
    smoother = SMOOTHERS[name](tripod=True, reference=30)
    desired = run(smoother, measured)
    assert smoother.lookahead >= 30  # it must wait for frame 30 before releasing frame 0
    np.testing.assert_allclose(desired, np.tile(measured[30], (80, 1)), atol=1e-9)


@pytest.mark.parametrize("name", SMOOTHERS)
def test_horizon_lock_holds_roll_at_the_reference_and_still_smooths_x_and_y(name):
    intended = pan(150)
    intended[:, 2] = np.radians(2) * np.sin(np.arange(150) / 20)  # a roll to take out
    measured = shaken(intended, seed=6)
    room = {"max_crop": 0.25} if name == "l1" else {}  # enough for the roll and the shake
    desired = run(SMOOTHERS[name](horizon_lock=True, reference=5, **room), measured)
    np.testing.assert_allclose(desired[:, 2], measured[5, 2], atol=1e-5)  # rad; 0.0006°
    assert jitter(desired) < jitter(measured) / 10


@pytest.mark.parametrize("name, tolerance", [("kalman", 0.5), ("gaussian", 0.5), ("l1", 1.5)])
def test_strength_in_seconds_smooths_the_same_at_25_and_50_fps(name, tolerance):
    """The same motion in seconds (a slow sway with a fast shake), sampled at 25 and 50 fps:
    the desired paths agree at the frames both rates share."""
    def motion(seconds):
        def wave(period, amplitude):
            return amplitude * np.sin(2 * np.pi * seconds / period)

        return np.column_stack([wave(6.0, 40) + wave(0.3, 3), wave(4.0, 20) + wave(0.25, 3),
                                wave(5.0, 0.02) + wave(0.35, 0.005)])

    slow = run(SMOOTHERS[name](), motion(np.arange(250) / 25), fps=25)
    fast = run(SMOOTHERS[name](), motion(np.arange(500) / 50), fps=50)
    assert rms(fast[::2], slow) < tolerance  # px; the shake alone is 4.2 px RMS
    assert jitter(slow) < jitter(motion(np.arange(250) / 25)) / 10


def test_gaussian_is_vid_stabs_kernel_and_ignores_weak_frames():
    smoother = GaussianSmoother(strength=0.5)
    smoother.start(caps(30))
    assert smoother.lookahead == 15  # vid.stab's smoothing=15 at 30 fps
    poses = np.zeros((31, 3))
    poses[15, 0] = 1.0
    desired = run(GaussianSmoother(strength=0.5), poses)
    kernel = np.exp(-((np.arange(31) - 15) / 7.5) ** 2)
    assert desired[15, 0] == pytest.approx(1 / kernel.sum())  # the full window, normalised
    weak = np.ones(31, bool)
    weak[15] = False
    assert not run(GaussianSmoother(strength=0.5), poses, weak)[:, 0].any()


def test_a_roll_through_pi_is_smoothed_without_a_jump():
    theta = np.linspace(3.0, 3.3, 60)
    poses = np.column_stack([np.zeros(60), np.zeros(60), np.angle(np.exp(1j * theta))])
    for name in ("gaussian", "l1"):
        desired = run(SMOOTHERS[name](), poses)
        steps = np.angle(np.exp(1j * np.diff(desired[:, 2])))
        assert np.abs(steps).max() < 0.05 and np.all(np.abs(desired[:, 2]) <= np.pi), name


# -- settings without effect, and misuse ------------------------------------------------------


@pytest.mark.parametrize("props, message", [
    ({"blend": 0.0, "strength": 1.0}, r"stages.smoother.strength: has no effect with blend: 0"),
    ({"tripod": True, "strength": 1.0}, r"strength: has no effect with tripod: true"),
    ({"tripod": True, "horizon_lock": True}, r"horizon_lock: has no effect with tripod"),
    ({"reference": 3}, r"reference: only applies to tripod or horizon_lock"),
])
def test_settings_without_effect_are_refused(props, message):
    for cls in SMOOTHERS.values():
        with pytest.raises(ConfigError, match=message):
            cls(**props)


def test_roll_settings_on_a_path_without_roll_are_refused_at_start():
    with pytest.raises(ConfigError, match=r"horizon_lock: has no effect on a translation path"):
        GaussianSmoother(horizon_lock=True).start(caps(transform=TranslationTransform))


def test_a_reference_past_the_end_is_an_error_naming_the_key():
    smoother = GaussianSmoother(tripod=True, reference=50)
    smoother.start(caps())
    assert [smoother.push(pose) for pose in np.zeros((10, 3))] == [[]] * 10
    with pytest.raises(ConfigError, match=r"stages.smoother.reference: frame 50 is past the end "
                                          r"of the path \(10 frames\)"):
        smoother.finish()


# A PathSmoother plugin as a user writes it: its own property only, nothing about the shared
# ones (the base adds them); max_shift redeclared with a default of its own.
TRAILING = """
from collections import deque

import numpy as np

import stabflow
from stabflow import Property
from stabflow.smoothing import PathSmoother


class Trailing(PathSmoother):
    name = "trailing"
    description = "The mean of the last `window` poses."
    properties = (
        Property("window", int, 4, "poses averaged", minimum=1),
        Property("max_shift", float, 50.0, "largest correction in x and y, px", minimum=0.0,
                 exclusive_minimum=True, nullable=True),
    )

    def prepare(self):
        self._poses = deque(maxlen=self.props["window"])
        return 0

    def smooth(self, pose, reliable):
        self._poses.append(pose)
        return [np.mean(self._poses, axis=0)]


@stabflow.hookimpl
def stabflow_register_stages(registry):
    registry.register(Trailing)
"""


@pytest.fixture
def trailing(tmp_path):
    path = tmp_path / "trailing.py"
    path.write_text(TRAILING)
    return path


def test_a_third_party_path_smoother_written_plainly_runs_with_every_shared_property(
        write_pipeline, trailing, clip, tmp_path):
    from conftest import TEST_STAGES

    path = write_pipeline(plugins=[str(TEST_STAGES), str(trailing)],
                          stages={"smoother": {"name": "trailing", "window": 8,
                                               "max_shift": 0.25}})
    config = load_pipeline(path)
    smoother = config.stages["smoother"]
    names = [prop.name for prop in smoother.info.cls.properties]
    assert names == [prop.name for prop in PathSmoother.properties] + ["window"]
    assert smoother.props["max_shift"] == 0.25 and smoother.props["blend"] == 1.0
    summary = Pipeline(config).run(clip, tmp_path / "out.mp4")
    assert summary.frames == 24
    corrections = np.abs(summary.desired - summary.path)
    # The clip pans 1 px a frame: a trailing mean of 8 frames lags 3.5 px, held to max_shift.
    assert 0.2 < corrections[:, 0].max() <= 0.25 + 1e-9
    with pytest.raises(ConfigError, match=r"stages.smoother.window: has no effect with tripod"):
        load_pipeline(path, ["smoother.tripod=true", "smoother.window=3"])


def test_a_subclass_s_property_with_a_shared_name_replaces_it_in_place():
    class Held(GaussianSmoother):
        name = "held"
        properties = (Property("blend", float, 0.5, "half", minimum=0.0, maximum=1.0),
                      Property("extra", int, 1, "its own"))

    names = [prop.name for prop in Held.properties]
    assert names == [prop.name for prop in GaussianSmoother.properties] + ["extra"]
    assert Held().props["blend"] == 0.5 and Held().props["strength"] == 0.5
    measured = shaken(sway(100), seed=7)
    assert inside(run(Held(max_crop=0.05), measured), measured, 0.05)
