"""Motion models of every transform kind against ground truth, through the public analysis step."""

import numpy as np
import pytest

from chain_support import on_objects
from stabflow import Analysis, Matches
from stabflow.errors import ConfigError
from stabflow.geometry import KINDS, Transform
from stabflow.plugins import PluginSet
from stabflow.synthetic import make_proxy
from stabflow_plugins.fuzzy import FuzzyClusterer
from stabflow_plugins.motion_models import (AffineMotion, HomographyMotion, SimilarityMotion,
                                            TranslationMotion)
from stabflow_plugins.rigid import RigidMotion
from stabflow_plugins.sift import SiftFeatures
from synthetic_kinds import corner_error, make_kind_clip

MODELS = {"translation": TranslationMotion, "rigid": RigidMotion, "similarity": SimilarityMotion,
          "affine": AffineMotion, "homography": HomographyMotion}
# Tolerance: every frame's corners within 0.3 px of the truth. Measured over six seeds, with a
# moving object: at most 0.11 px at 160x120 (translation to affine), the homography 0.09 px at
# 320x240 (at 160x120, ~60 matches leave its 8 parameters 0.2-0.4 px uncertain at the corners).
MAX_CORNER_PX = 0.3


def analyse(model, clip, proxy_width=None):
    """(Matches, MotionEstimate) of every frame after the first, through Analysis.step."""
    analysis = Analysis(SiftFeatures(), FuzzyClusterer(), model)
    steps = [analysis.step(make_proxy(frame, proxy_width or clip.width, index))
             for index, frame in enumerate(clip.frames())]
    return [(step.matches, step.estimate) for step in steps[1:]]


# Each model on steps of its own kind, and the most general model on steps of every kind.
CASES = [(kind, kind, (160, 120)) for kind in list(MODELS)[:-1]] + [
    (kind, "homography", (320, 240)) for kind in MODELS]


@pytest.mark.parametrize("objects", [0, 1])
@pytest.mark.parametrize("kind, model, size", CASES)
def test_recovered_steps_match_ground_truth(kind, model, size, objects):
    clip = make_kind_clip(KINDS[kind], *size, n_frames=8, objects=objects, seed=3)
    results = analyse(MODELS[model](), clip)
    object_used = 0
    for index, (matches, estimate) in enumerate(results, start=1):
        assert estimate.status == "ok", (index, estimate.reason)
        assert isinstance(estimate.transform, MODELS[model].transform)
        error = corner_error(estimate.transform, clip.motions[index], clip.width, clip.height)
        assert error < MAX_CORNER_PX, (index, error)
        on = on_objects(clip, index, matches.curr_xy)
        object_used += np.count_nonzero(estimate.used & on)
        groups = estimate.groups  # the clusters ``show`` colours
        assert groups.shape == (len(matches),) and groups.min() >= -1
        if objects and on.sum() >= 3:  # the object's matches are mostly outside the scene's
            scene = np.bincount(groups[estimate.used & (groups >= 0)]).argmax()
            assert np.mean(groups[on] != scene) > 0.5, (index, groups[on], scene)
    assert object_used <= 0.02 * sum(estimate.n_used for _, estimate in results)


@pytest.mark.parametrize("model", ["similarity", "homography"])
def test_ground_truth_from_a_half_size_proxy(model):
    clip = make_kind_clip(KINDS[model], 320, 240, n_frames=6, objects=1, seed=5)
    for index, (_, estimate) in enumerate(analyse(MODELS[model](), clip, 160), start=1):
        error = corner_error(estimate.transform, clip.motions[index], 320, 240)
        assert estimate.status == "ok" and error < MAX_CORNER_PX, (index, error)


@pytest.mark.parametrize("model", ["translation", "similarity", "homography"])
def test_trust_goes_to_the_background(model):
    clip = make_kind_clip(KINDS[model], 160, 120, n_frames=16, objects=1, seed=7)
    results = analyse(MODELS[model](), clip)
    background, moving = [], []
    for index, (matches, _) in enumerate(results, start=1):
        on = on_objects(clip, index, matches.curr_xy)
        background.append(matches.trust[~on].mean())
        moving.append(matches.trust[on].mean())
    assert np.mean(background[-5:]) > 3.0 * np.mean(moving[-5:])


def matches_of(prev, curr, angle_change=0.0):
    n = len(prev)
    angles = np.zeros(n)
    return Matches(np.arange(n), prev, curr, angles, angles + angle_change, np.ones(n), n)


@pytest.mark.parametrize("model", list(MODELS))
@pytest.mark.parametrize("n", [0, 1, 5, 7])
def test_too_few_matches_are_weak_with_identity(model, n):
    prev = np.random.default_rng(n).uniform(-60, 60, (n, 2))
    estimate = MODELS[model]().estimate(matches_of(prev, prev + 1.0), FuzzyClusterer())
    assert estimate.status == "weak" and "fewer than 8" in estimate.reason
    assert estimate.used.shape == (n,) and not estimate.used.any()
    np.testing.assert_allclose(estimate.transform.params, np.eye(3))


GRID = np.stack(np.meshgrid(np.linspace(-70, 70, 8), np.linspace(-50, 50, 6)), -1).reshape(-1, 2)


@pytest.mark.parametrize("model, params, reason", [
    ("similarity", np.diag([1.6, 1.6, 1.0]), "scales by"),
    ("affine", np.diag([-1.0, 1.0, 1.0]), "mirrors"),
    ("affine", np.diag([1.0, 0.5, 1.0]), "scales by"),
    ("homography", np.array([[1.0, 0, 0], [0, 1.0, 0], [2e-3, 0, 1.0]]), "perspective"),
])
def test_an_absurd_step_is_weak(model, params, reason):
    curr = Transform(params)(GRID)
    estimate = MODELS[model]().estimate(matches_of(GRID, curr), FuzzyClusterer())
    assert estimate.status == "weak" and reason in estimate.reason
    np.testing.assert_allclose(estimate.transform.params, np.eye(3))


@pytest.mark.parametrize("model", ["similarity", "affine", "homography"])
def test_exact_steps_are_recovered_without_orientations(model):
    true = KINDS[model].from_vector([3.0, -2.0, 0.02, 1.03, 1.01, 0.01, 1e-4, -1e-4]
                                    [:len(KINDS[model].components)])
    matches = matches_of(GRID, true(GRID), angle_change=np.nan)
    estimate = MODELS[model]().estimate(matches, FuzzyClusterer())
    assert estimate.status == "ok" and estimate.used.all()
    np.testing.assert_allclose(estimate.transform.params, true.params, atol=1e-6)


def test_min_matches_below_what_determines_the_model_is_refused():
    with pytest.raises(ConfigError, match="min_matches"):
        HomographyMotion(min_matches=3)
    assert HomographyMotion(min_matches=4).props["min_matches"] == 4


def test_same_input_gives_the_same_output():
    clip = make_kind_clip(KINDS["homography"], 160, 120, n_frames=5, objects=1, seed=2)
    first, second = analyse(HomographyMotion(), clip), analyse(HomographyMotion(), clip)
    for (_, a), (_, b) in zip(first, second):
        np.testing.assert_array_equal(a.transform.params, b.transform.params)
        np.testing.assert_array_equal(a.used, b.used)


def test_models_register_with_their_kinds_examples_and_documented_properties():
    registry = PluginSet(extra=["stabflow_plugins.motion_models"]).registry
    for name, model in MODELS.items():
        info = registry.get("motion", name, "test")
        assert info.cls is model and info.cls.transform is KINDS[name]
        assert info.cls.example and all(p.doc for p in info.cls.properties)
