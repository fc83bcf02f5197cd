import cv2
import numpy as np
import pytest

from chain_support import track
from stabflow.geometry import RigidTransform, wrap_angle
from stabflow.synthetic import make_clip, make_proxy
from stabflow_plugins.sift import SiftFeatures


def rotated(frame: np.ndarray, transform: RigidTransform) -> np.ndarray:
    """``frame`` as seen after the camera motion ``transform`` (previous -> current)."""
    height, width = frame.shape[:2]
    return cv2.warpAffine(frame, transform.inverse.to_pixels(width, height)[:2], (width, height),
                          flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                          borderMode=cv2.BORDER_REFLECT)


@pytest.mark.parametrize("degrees", [-20.0, -3.0, 4.0, 25.0])
def test_sift_me_beta_is_the_frame_rotation(degrees):
    frame = make_clip(320, 240, n_frames=1, seed=2).frame(0)
    motion = RigidTransform(rotation=np.radians(degrees), translation=(3.0, -2.0))
    features = SiftFeatures()
    track(features, make_proxy(frame, 320, 0))
    matches = track(features, make_proxy(rotated(frame, motion), 320, 1))
    assert len(matches) > 50
    beta = matches.sift_me[:, 0]
    # Tolerance: SIFT orientations are histogram peaks, good to about a degree each.
    assert abs(np.degrees(np.median(wrap_angle(beta - motion.theta)))) < 1.0
    residuals = motion.residuals(matches.prev_xy, matches.curr_xy)
    assert np.median(residuals) < 0.3


def test_points_are_full_resolution_and_centred():
    clip = make_clip(640, 480, n_frames=2, seed=4)
    features = SiftFeatures()
    track(features, make_proxy(clip.frame(0), 320, 0))
    matches = track(features, make_proxy(clip.frame(1), 320, 1))
    residuals = clip.motions[1].residuals(matches.prev_xy, matches.curr_xy)
    assert np.median(residuals) < 0.5  # proxy pixels are 2 px here
    assert np.abs(matches.curr_xy).max(axis=0)[0] > 200


def test_first_frame_is_empty_then_tracks_keep_ids_and_trust():
    clip = make_clip(160, 120, n_frames=3, seed=1)
    features = SiftFeatures(nominal_trust=2.0)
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


def test_lost_features_are_dropped_and_new_ones_get_new_ids():
    a = make_clip(160, 120, n_frames=1, seed=1).frame(0)
    b = make_clip(160, 120, n_frames=1, seed=2).frame(0)
    features = SiftFeatures()
    track(features, make_proxy(a, 160, 0))
    tracked = track(features, make_proxy(a, 160, 1))
    track(features, make_proxy(b, 160, 2))  # a different scene: almost nothing survives
    back = track(features, make_proxy(a, 160, 3))
    assert len(back) < 0.1 * len(tracked)


def test_reset_restarts_tracks_at_nominal_trust():
    frame = make_clip(160, 120, n_frames=1).frame(0)
    features = SiftFeatures(nominal_trust=2.0)
    track(features, make_proxy(frame, 160, 0))
    before = track(features, make_proxy(frame, 160, 1))
    features.reward(before.ids, 5.0)
    features.reset()
    after = track(features, make_proxy(frame, 160, 2))
    assert len(after) == len(before) > 30  # still matchable: the frame after a cut is tracked
    assert np.all(after.trust == 2.0)  # but nothing keeps the trust it had earned
    assert not set(after.ids) & set(before.ids)  # and the tracks are new


@pytest.mark.parametrize("mutual", [True, False])
def test_matching_options_keep_tracks_unique(mutual):
    clip = make_clip(160, 120, n_frames=2, seed=6)
    features = SiftFeatures(mutual=mutual, ratio=0.9)
    track(features, make_proxy(clip.frame(0), 160, 0))
    matches = track(features, make_proxy(clip.frame(1), 160, 1))
    assert len(np.unique(matches.ids)) == len(matches) > 30


def test_blank_frames_do_not_crash():
    features = SiftFeatures()
    for index in range(3):
        matches = track(features, make_proxy(np.zeros((120, 160, 3), np.uint8), 160, index))
        assert len(matches) == 0 and matches.sift_me.shape == (0, 3)
