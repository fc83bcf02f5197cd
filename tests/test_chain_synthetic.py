import numpy as np

from stabflow.geometry import RigidTransform
from stabflow.plugins import PluginSet
from stabflow.synthetic import make_clip, make_proxy, trajectory_error


def test_poses_accumulate_motions_like_the_runner():
    clip = make_clip(n_frames=10, pan_px_per_frame=(1.5, -0.5), seed=3)
    np.testing.assert_allclose(clip.poses[0], 0.0)
    pose = RigidTransform()
    for t in range(1, len(clip)):
        pose = clip.motions[t] @ pose
        np.testing.assert_allclose(pose.vector, clip.poses[t], atol=1e-9)


def test_rendering_follows_the_pose_convention():
    # A background point at p in frame 0 must be seen at pose[t](p) in frame t.
    clip = make_clip(160, 120, n_frames=4, shake_px=5, shake_deg=2, seed=5)
    first, later = clip.frame(0).astype(float), clip.frame(3).astype(float)
    pose = RigidTransform.from_vector(clip.poses[3])
    grid = np.stack(np.meshgrid(np.arange(-50, 51, 5), np.arange(-35, 36, 5)), -1).reshape(-1, 2)
    seen = pose(grid) + [79.5, 59.5]
    here = grid + [79.5, 59.5]
    picked = later[np.round(seen[:, 1]).astype(int), np.round(seen[:, 0]).astype(int)]
    wrong = later[np.round(here[:, 1]).astype(int), np.round(here[:, 0]).astype(int)]
    truth = first[here[:, 1].astype(int), here[:, 0].astype(int)]
    assert np.abs(picked - truth).mean() < 0.3 * np.abs(wrong - truth).mean()


def test_same_seed_same_clip_and_different_seed_differs():
    a, b, c = (make_clip(n_frames=3, objects=2, seed=s) for s in (7, 7, 8))
    assert all(np.array_equal(x, y) for x, y in zip(a.frames(), b.frames()))
    np.testing.assert_array_equal(a.poses, b.poses)
    assert not np.array_equal(a.frame(0), c.frame(0))


def test_objects_cover_about_a_fifth_and_move():
    clip = make_clip(160, 120, n_frames=20, objects=2, object_area=0.2, seed=1)
    assert 0.12 < clip.object_mask(0).mean() < 0.25
    assert not np.array_equal(clip.object_mask(0), clip.object_mask(19))


def test_proxy_maps_back_to_full_resolution():
    frame = make_clip(320, 240, n_frames=1).frame(0)
    proxy = make_proxy(frame, 160)
    assert proxy.image.shape == (120, 160) and proxy.scale == 2.0
    np.testing.assert_allclose(proxy.to_frame([[79.5, 59.5]]), [[0.0, 0.0]])


def test_trajectory_error():
    true = np.zeros((4, 3))
    estimated = true + [3.0, 4.0, np.radians(2.0)]
    px, deg = trajectory_error(estimated, true)
    assert np.isclose(px, 5.0) and np.isclose(deg, 2.0)


def test_default_stages_register_through_their_entry_points():
    registry = PluginSet(extra=[
        "stabflow_plugins.sift", "stabflow_plugins.fuzzy", "stabflow_plugins.rigid",
        "stabflow_plugins.kalman", "stabflow_plugins.warp"]).registry
    for kind, name in [("features", "sift"), ("clusterer", "fuzzy"), ("motion", "rigid"),
                       ("smoother", "kalman"), ("compensator", "warp")]:
        info = registry.get(kind, name, "test")
        assert info.cls.example and all(p.doc for p in info.cls.properties)
