import numpy as np
import pytest

from chain_support import analyse, on_objects
from stabflow import Matches, Pipeline
from stabflow.clustered import rotate
from stabflow.config import preset_path
from stabflow.errors import ConfigError
from stabflow.synthetic import make_clip, motion_error, trajectory_error
from stabflow_plugins.fuzzy import FuzzyClusterer
from stabflow_plugins.rigid import RigidMotion

# Tolerances: every frame within 0.15 px and 0.05° of the truth (measured: ~0.04 px, ~0.03°).
MAX_PX, MAX_DEG = 0.15, 0.05


@pytest.mark.parametrize("size, proxy_width", [((160, 120), 160), ((320, 240), 320),
                                               ((320, 240), 160)])
def test_per_frame_motion_matches_ground_truth(size, proxy_width):
    clip = make_clip(*size, n_frames=15, shake_px=4.0, shake_deg=1.0,
                     pan_px_per_frame=(1.0, 0.5), seed=10)
    results, path = analyse(clip, proxy_width)
    scale = size[0] / proxy_width
    for index, (_, estimate) in enumerate(results, start=1):
        assert estimate.status == "ok"
        px, deg = motion_error(estimate.transform, clip.motions[index])
        assert px < MAX_PX * scale and deg < MAX_DEG * scale, (index, px, deg)
    drift_px, drift_deg = trajectory_error(path, clip.poses)
    assert drift_px < 0.3 * scale and drift_deg < 0.1


def test_background_wins_over_moving_objects_and_keeps_the_trust():
    clip = make_clip(160, 120, n_frames=30, objects=2, object_area=0.2, seed=1)
    results, _ = analyse(clip)
    background_trust, object_trust, object_used = [], [], 0
    for index, (matches, estimate) in enumerate(results, start=1):
        px, deg = motion_error(estimate.transform, clip.motions[index])
        assert px < MAX_PX and deg < MAX_DEG, (index, px, deg)
        on = on_objects(clip, index, matches.curr_xy)
        assert on.any()
        object_used += np.count_nonzero(estimate.used & on)
        background_trust.append(matches.trust[~on].mean())
        object_trust.append(matches.trust[on].mean())
    assert object_used <= 0.02 * sum(e.n_used for _, e in results)
    assert np.mean(background_trust[-10:]) > 3.0 * np.mean(object_trust[-10:])
    assert background_trust[-1] > background_trust[0] + 2.0


def test_same_input_and_seed_give_the_same_output():
    clip = make_clip(160, 120, n_frames=8, objects=1, seed=4)
    first, path_a = analyse(clip, seed=3)
    second, path_b = analyse(clip, seed=3)
    np.testing.assert_array_equal(path_a, path_b)
    for (ma, ea), (mb, eb) in zip(first, second):
        np.testing.assert_array_equal(ea.used, eb.used)
        np.testing.assert_array_equal(ma.trust, mb.trust)


def hard_frame_estimates(frames):
    results, _ = analyse(None, 160, frames)
    return [estimate for _, estimate in results]


def test_black_and_flat_frames_are_weak_with_identity():
    clip = make_clip(160, 120, n_frames=6, seed=2)
    frames = list(clip.frames())
    frames[2] = np.zeros_like(frames[2])
    frames[4] = np.full_like(frames[4], 128)
    statuses = [e.status for e in hard_frame_estimates(frames)]
    # Frame 2 and 4 have nothing; frames 3 and 5 have nothing to match against.
    assert statuses == ["ok", "weak", "weak", "weak", "weak"]
    for estimate in hard_frame_estimates(frames)[1:]:
        np.testing.assert_allclose(estimate.transform.params, np.eye(3))


def test_a_cut_to_another_scene_is_flagged():
    before = list(make_clip(160, 120, n_frames=4, seed=1).frames())
    after = list(make_clip(160, 120, n_frames=4, seed=99).frames())
    estimates = hard_frame_estimates(before + after)
    statuses = [e.status for e in estimates]
    # Frame 4 is the cut; the reset restarts tracks on it, so frame 5 is tracked again.
    assert statuses == ["ok", "ok", "ok", "cut", "ok", "ok", "ok"]
    np.testing.assert_allclose(estimates[3].transform.params, np.eye(3))


@pytest.mark.parametrize("n", [0, 1, 2, 3])
def test_few_matches_never_raise(n):
    rng = np.random.default_rng(n)
    prev = rng.uniform(-50, 50, (n, 2))
    matches = Matches(np.arange(n), prev, prev + 1.0, np.zeros(n), np.zeros(n), np.ones(n), n)
    estimate = RigidMotion().estimate(matches, FuzzyClusterer())
    assert estimate.status == "weak" and estimate.used.shape == (n,)
    assert RigidMotion(min_matches=2).estimate(matches, FuzzyClusterer()).status in ("ok", "weak")


@pytest.mark.parametrize("n", [1, 2, 3])
def test_the_papers_motion_screens_nothing_a_single_feature_gives_the_estimate(n):
    # paper.yaml's motion stage: min_matches 1, cut_fraction 0, the means of eqs. (7)-(8).
    # One to three features under a known rotation and translation, out of 500 detected (a
    # cut by the default's screening): each estimate is the truth, and the frame is ok.
    pipeline = Pipeline.from_yaml(preset_path("paper"))
    motion, clusterer = pipeline.build("motion"), pipeline.build("clusterer")
    theta, shift = np.radians(1.5), np.array([4.0, -2.0])
    prev = np.random.default_rng(n).uniform(-60, 60, (n, 2))
    curr = rotate(prev, theta) + shift
    angles = np.linspace(0.1, 1.0, n)
    matches = Matches(np.arange(n), prev, curr, angles, angles + theta, np.ones(n), 500)
    estimate = motion.estimate(matches, clusterer)
    assert estimate.status == "ok" and estimate.used.all()
    assert estimate.transform.theta == pytest.approx(theta, abs=1e-9)
    np.testing.assert_allclose(estimate.transform.translation, shift, atol=1e-9)
    assert motion.estimate(Matches.empty(500), clusterer).status == "weak"  # nothing to fit


def test_features_without_orientation_still_give_motion():
    rng = np.random.default_rng(0)
    prev = rng.uniform(-80, 80, (40, 2))
    theta, shift = np.radians(2.0), np.array([3.0, -1.0])
    c, s = np.cos(theta), np.sin(theta)
    curr = prev @ np.array([[c, s], [-s, c]]) + shift
    nan = np.full(40, np.nan)
    matches = Matches(np.arange(40), prev, curr, nan, nan, np.ones(40), 40)
    estimate = RigidMotion().estimate(matches, FuzzyClusterer())
    assert estimate.status == "ok"
    assert abs(estimate.transform.theta - theta) < 1e-9
    np.testing.assert_allclose(estimate.transform.translation, shift, atol=1e-9)


def test_the_final_rotation_comes_from_the_points_unless_refine_is_off():
    """Orientations 0.5° off the truth: refine: false keeps the paper's θ, the mean β of the
    best cluster; refine: true refits θ on the points."""
    rng = np.random.default_rng(1)
    prev = rng.uniform(-80, 80, (40, 2))
    theta, shift = np.radians(2.0), np.array([3.0, -1.0])
    c, s = np.cos(theta), np.sin(theta)
    curr = prev @ np.array([[c, s], [-s, c]]) + shift
    beta = theta + np.radians(0.5) + rng.normal(0.0, 1e-4, 40)
    matches = Matches(np.arange(40), prev, curr, np.zeros(40), beta, np.ones(40), 40)
    paper = RigidMotion(refine=False).estimate(matches, FuzzyClusterer())
    assert paper.status == "ok"
    assert abs(paper.transform.theta - (theta + np.radians(0.5))) < 1e-4
    refined = RigidMotion().estimate(matches, FuzzyClusterer())
    assert abs(refined.transform.theta - theta) < 1e-9


def test_refit_settings_without_refine_are_refused():
    with pytest.raises(ConfigError, match="inlier_sigmas: has no effect with refine: false"):
        RigidMotion(refine=False, inlier_sigmas=2.0)


def test_eq7_and_eq8_on_a_hand_computed_feature():
    """A feature at (10, 0) in frame t−1, the camera turned by 90° and moved by (1, 2): eq. (7)
    puts it at R(90°)(10, 0) + (1, 2) = (1, 12); eq. (8) with θ̂ = 90° gives back (1, 2), and
    with θ̂ = 0 the translation that a wrong rotation leaves, (1 − 10, 12) = (−9, 12)."""
    from stabflow.clustered import rotate, translations

    prev = np.array([[10.0, 0.0]])
    curr = rotate(prev, np.pi / 2) + [1.0, 2.0]
    np.testing.assert_allclose(curr, [[1.0, 12.0]], atol=1e-12)
    np.testing.assert_allclose(translations(prev, curr, np.pi / 2), [[1.0, 2.0]], atol=1e-12)
    np.testing.assert_allclose(translations(prev, curr, 0.0), [[-9.0, 12.0]], atol=1e-12)
