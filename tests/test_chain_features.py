import cv2
import numpy as np
import pytest

from chain_support import analyse, on_objects, track
from stabflow import Analysis
from stabflow.geometry import RigidTransform, wrap_angle
from stabflow.synthetic import make_clip, make_proxy, motion_error, trajectory_error
from stabflow_plugins.clusterers import NoClusterer, RansacClusterer
from stabflow_plugins.fuzzy import FuzzyClusterer
from stabflow_plugins.klt import KltFeatures
from stabflow_plugins.motion_models import (AffineMotion, HomographyMotion, SimilarityMotion,
                                            TranslationMotion)
from stabflow_plugins.orb import OrbFeatures
from stabflow_plugins.rigid import RigidMotion
from stabflow_plugins.sift import SiftFeatures

BACKENDS = [SiftFeatures, OrbFeatures, KltFeatures]
DESCRIBED = [SiftFeatures, OrbFeatures]  # the backends matching descriptors


def rotated(frame: np.ndarray, transform: RigidTransform) -> np.ndarray:
    """``frame`` as seen after the camera motion ``transform`` (previous -> current)."""
    height, width = frame.shape[:2]
    return cv2.warpAffine(frame, transform.inverse.to_pixels(width, height)[:2], (width, height),
                          flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                          borderMode=cv2.BORDER_REFLECT)


# Tolerances: SIFT orientations are histogram peaks, good to about a degree each; ORB's are the
# direction of a small patch's intensity centroid, coarser. Positions: SIFT's and KLT's are
# sub-pixel; ORB's FAST corners are refined to sub-pixel too, less reliably.
BETA_DEG = {SiftFeatures: 1.0, OrbFeatures: 2.0}
MEDIAN_PX = {SiftFeatures: 0.3, OrbFeatures: 0.6, KltFeatures: 0.2}


@pytest.mark.parametrize("backend, degrees", [
    (backend, degrees) for backend in BACKENDS for degrees in (-20.0, -3.0, 4.0, 25.0)
    # Lucas-Kanade's window model is a shift: a 20° turn in one frame step is beyond it.
    if backend is not KltFeatures or abs(degrees) < 10])
def test_matches_follow_the_frame_motion_and_beta_is_its_rotation(backend, degrees):
    frame = make_clip(320, 240, n_frames=1, seed=2).frame(0)
    motion = RigidTransform(rotation=np.radians(degrees), translation=(3.0, -2.0))
    features = backend()
    track(features, make_proxy(frame, 320, 0))
    matches = track(features, make_proxy(rotated(frame, motion), 320, 1))
    assert len(matches) > 50
    beta = matches.sift_me[:, 0]
    if backend.orientation:
        assert abs(np.degrees(np.median(wrap_angle(beta - motion.theta)))) < BETA_DEG[backend]
    else:
        assert np.isnan(beta).all()
    residuals = motion.residuals(matches.prev_xy, matches.curr_xy)
    assert np.median(residuals) < MEDIAN_PX[backend]


def test_inspect_says_which_backends_give_orientation():
    assert SiftFeatures.traits()["orientation"].startswith("yes")
    assert OrbFeatures.traits()["orientation"].startswith("yes")
    assert KltFeatures.traits()["orientation"].startswith("no")


@pytest.mark.parametrize("backend", BACKENDS)
def test_points_are_full_resolution_and_centred(backend):
    clip = make_clip(640, 480, n_frames=2, seed=4)
    features = backend()
    track(features, make_proxy(clip.frame(0), 320, 0))
    matches = track(features, make_proxy(clip.frame(1), 320, 1))
    residuals = clip.motions[1].residuals(matches.prev_xy, matches.curr_xy)
    assert np.median(residuals) < 0.5  # proxy pixels are 2 px here
    assert np.abs(matches.curr_xy).max(axis=0)[0] > 200


@pytest.mark.parametrize("backend", BACKENDS)
def test_first_frame_is_empty_then_tracks_keep_ids_and_trust(backend):
    clip = make_clip(160, 120, n_frames=3, seed=1)
    features = backend(nominal_trust=2.0)
    first = track(features, make_proxy(clip.frame(0), 160, 0))
    assert len(first) == 0 and first.detected > 50
    second = track(features, make_proxy(clip.frame(1), 160, 1))
    assert len(second) > 30 and len(np.unique(second.ids)) == len(second)
    np.testing.assert_array_equal(second.trust, 2.0)
    rewarded = second.ids[: len(second) // 2]
    features.reward(rewarded, 5.0)
    third = track(features, make_proxy(clip.frame(2), 160, 2))
    carried = np.isin(third.ids, rewarded)
    assert carried.any() and (~carried).any()
    np.testing.assert_array_equal(third.trust[carried], 7.0)
    np.testing.assert_array_equal(third.trust[~carried], 2.0)
    assert np.isin(third.ids, second.ids).mean() > 0.5


@pytest.mark.parametrize("backend", BACKENDS)
def test_lost_features_are_dropped_and_new_ones_get_new_ids(backend):
    a = make_clip(160, 120, n_frames=1, seed=1).frame(0)
    b = make_clip(160, 120, n_frames=1, seed=2).frame(0)
    features = backend()
    track(features, make_proxy(a, 160, 0))
    tracked = track(features, make_proxy(a, 160, 1))
    track(features, make_proxy(b, 160, 2))  # a different scene: almost nothing survives
    back = track(features, make_proxy(a, 160, 3))
    assert len(back) < 0.1 * len(tracked)


@pytest.mark.parametrize("backend", BACKENDS)
def test_reset_restarts_tracks_at_nominal_trust(backend):
    frame = make_clip(160, 120, n_frames=1).frame(0)
    features = backend(nominal_trust=2.0)
    track(features, make_proxy(frame, 160, 0))
    before = track(features, make_proxy(frame, 160, 1))
    features.reward(before.ids, 5.0)
    features.reset()
    after = track(features, make_proxy(frame, 160, 2))
    assert len(before) > 30 and len(after) >= 0.9 * len(before)  # the frame after a cut is tracked
    assert np.all(after.trust == 2.0)  # but nothing keeps the trust it had earned
    assert not set(after.ids) & set(before.ids)  # and the tracks are new


@pytest.mark.parametrize("backend", DESCRIBED)
@pytest.mark.parametrize("mutual", [True, False])
def test_matching_options_keep_tracks_unique(backend, mutual):
    clip = make_clip(160, 120, n_frames=2, seed=6)
    features = backend(mutual=mutual, ratio=0.9)
    track(features, make_proxy(clip.frame(0), 160, 0))
    matches = track(features, make_proxy(clip.frame(1), 160, 1))
    assert len(np.unique(matches.ids)) == len(matches) > 30


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("height, width", [(120, 160), (2, 2)])  # 2x2: no keypoints either
def test_blank_frames_do_not_crash(backend, height, width):
    features = backend()
    for index in range(3):
        frame = np.zeros((height, width, 3), np.uint8)
        matches = track(features, make_proxy(frame, width, index))
        assert len(matches) == 0 and matches.sift_me.shape == (0, 3)


def test_klt_tops_tracks_up_where_they_died():
    clip = make_clip(320, 240, n_frames=2, seed=3)
    features = KltFeatures(max_features=150)
    first = track(features, make_proxy(clip.frame(0), 320, 0))
    assert first.detected == 150
    covered = clip.frame(1).copy()
    covered[:, :160] = 0  # the left half goes black: its tracks die
    matches = track(features, make_proxy(covered, 320, 1))
    assert 30 < len(matches) < 120 and np.all(matches.curr_xy[:, 0] > -5)
    after = track(features, make_proxy(covered, 320, 2))
    assert after.detected == 150 and len(after) >= 0.9 * 150  # topped up, on the right half


def test_ransac_consensus_is_the_frame_motion_not_the_object():
    rng = np.random.default_rng(0)
    prev = rng.uniform(-150, 150, (200, 2))
    camera = RigidTransform(rotation=np.radians(1.5), translation=(4.0, -2.0))
    curr = camera(prev)
    curr[:60] = prev[:60] + [15.0, 3.0]  # a subject crossing 30 % of the matches
    curr[60:] += rng.normal(0, 0.3, (140, 2))
    nan = np.full(200, np.nan)
    from stabflow import Matches
    matches = Matches(np.arange(200), prev, curr, nan, nan, np.ones(200), 200)
    agree = RansacClusterer().consensus(matches)
    assert not agree[:60].any() and agree[60:].mean() > 0.95
    assert NoClusterer().consensus(matches).all()
    estimate = RigidMotion().estimate(matches, RansacClusterer())
    px, deg = motion_error(estimate.transform, camera)
    assert px < 0.2 and deg < 0.05


def test_ransac_values_consensus_is_the_densest_value():
    values = np.concatenate([np.full((30, 2), [2.0, 1.0]), np.full((20, 2), [9.0, 9.0])])
    values[:30] += np.random.default_rng(1).normal(0, 0.1, (30, 2))
    clustering = RansacClusterer().cluster(values, np.ones(50))
    assert clustering.members[:30].all() and not clustering.members[30:].any()
    np.testing.assert_allclose(clustering.centroid, [2.0, 1.0], atol=0.1)


# Every backend with every clusterer, on a shaky panning clip crossed by moving objects: the
# camera path within these RMS bounds of the truth (SIFT and KLT measured ~0.1 px; ORB's
# corners are coarser).
PATH_PX = {SiftFeatures: 0.4, OrbFeatures: 1.5, KltFeatures: 0.4}


@pytest.mark.parametrize("clusterer", [FuzzyClusterer, RansacClusterer, NoClusterer])
@pytest.mark.parametrize("backend", BACKENDS)
def test_every_backend_and_clusterer_recovers_the_path(backend, clusterer):
    clip = make_clip(320, 240, n_frames=30, shake_px=3.0, shake_deg=0.5,
                     pan_px_per_frame=(1.5, 0.5), objects=2, object_area=0.1, seed=11)
    analysis = Analysis(backend(), clusterer(), RigidMotion())
    results, path = analyse(clip, 320, analysis=analysis)
    assert all(estimate.status == "ok" for _, estimate in results)
    px, deg = trajectory_error(path, clip.poses)
    assert px < PATH_PX[backend] and deg < 0.3, (px, deg)


@pytest.mark.parametrize("motion", [TranslationMotion, SimilarityMotion, AffineMotion,
                                    HomographyMotion])
def test_klt_and_ransac_feed_every_motion_model(motion):
    clip = make_clip(320, 240, n_frames=20, shake_px=3.0, shake_deg=0.0,
                     pan_px_per_frame=(1.0, 0.5), objects=1, object_area=0.1, seed=12)
    results, _ = analyse(clip, 320, analysis=Analysis(KltFeatures(), RansacClusterer(), motion()))
    grid = np.stack(np.meshgrid(np.linspace(-150, 150, 7), np.linspace(-110, 110, 5)), -1)
    grid = grid.reshape(-1, 2)
    for index, (matches, estimate) in enumerate(results, start=1):
        assert estimate.status == "ok", index
        error = np.linalg.norm(estimate.transform(grid) - clip.motions[index](grid), axis=1)
        assert error.max() < 0.5, (index, error.max())  # over the whole frame
        on = on_objects(clip, index, matches.curr_xy)
        assert np.count_nonzero(estimate.used & on) <= 0.05 * np.count_nonzero(on) + 1


def test_best_matches_keeps_what_the_ratio_test_and_the_mutual_check_accept():
    """Against a brute-force reading of the rules on random distances, with ties planted: a
    row's nearest column is kept when it is under ``ratio`` times the second nearest (a tie for
    the nearest never is), the column's nearest row is that row (mutual), and a column claimed
    twice goes to the closer row."""
    from stabflow.features import best_matches

    rng = np.random.default_rng(11)
    for trial in range(20):
        distance = rng.integers(0, 50, size=(30, 25)).astype(np.float32)  # many ties
        if trial % 2:
            distance[3, :] = 7.0  # a row that is all one tie
        for mutual in (True, False):
            rows, columns = best_matches(distance, 0.8, mutual)
            expected = {}
            for row in range(distance.shape[0]):
                ordered = np.sort(distance[row])
                column = int(np.argmin(distance[row]))
                if not ordered[0] < 0.8 * ordered[1]:
                    continue
                if mutual and int(np.argmin(distance[:, column])) != row:
                    continue
                if column not in expected or distance[row, column] < \
                        distance[expected[column], column]:
                    expected[column] = row
            assert sorted(zip(rows.tolist(), columns.tolist())) == \
                sorted((row, column) for column, row in expected.items())
