import numpy as np
import pytest

from stabflow import Chain, Picture, RigidTransform, SimilarityTransform
from stabflow.errors import StabflowError
from stabflow.engine.chain import Stabilizer
from stabflow_plugins.fills import BlackFill, ReflectFill, ReplicateFill
from stabflow.synthetic import make_clip
from stabflow_plugins.fuzzy import FuzzyClusterer
from stabflow_plugins.kalman import KalmanSmoother
from stabflow_plugins.rigid import RigidMotion
from stabflow_plugins.sift import SiftFeatures
from stabflow_plugins.warp import WarpCompensator


def bgr_picture(frame):
    return Picture([frame], [(1.0, 1.0)], frame.shape[1], frame.shape[0], [0.0])


def compensated(picture, warp, fill=None, **warp_props):
    """``picture`` through the warp compensator and ``fill`` (black) as a run's chain does."""
    from fractions import Fraction

    from stabflow import Frame

    chain = Chain({"compensator": WarpCompensator(**warp_props), "fill": fill or BlackFill()})
    return chain.compensate(Frame(0, 0, Fraction(1, 25), picture), warp)


def yuv420_picture(width=64, height=48, dtype=np.uint8, luma=100, chroma=90):
    chroma_plane = np.full((height // 2, width // 2), chroma, dtype)
    planes = [np.full((height, width), luma, dtype), chroma_plane, chroma_plane.copy()]
    return Picture(planes, [(1.0, 1.0), (0.5, 0.5), (0.5, 0.5)], width, height, [16, 128, 128])


def test_warp_undoes_a_known_motion():
    clip = make_clip(160, 120, n_frames=2, shake_px=5, shake_deg=2, seed=3)
    pose = RigidTransform.from_vector(clip.poses[1])
    # Output p shows frame 1 at pose(p): the frame-0 content at p.
    out = WarpCompensator().compensate(bgr_picture(clip.frame(1)), pose).planes[0]
    centre = (slice(20, 100), slice(20, 140))
    error = np.abs(out[centre].astype(float) - clip.frame(0)[centre]).mean()
    unwarped = np.abs(clip.frame(1)[centre].astype(float) - clip.frame(0)[centre]).mean()
    assert error < 4.0 and error < 0.2 * unwarped


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16])
@pytest.mark.parametrize("interpolation", ["nearest", "linear", "cubic", "lanczos"])
def test_planes_keep_dtype_shape_and_black_level(dtype, interpolation):
    picture = yuv420_picture(dtype=dtype)
    shift = RigidTransform(translation=(20.0, 0.0))  # output x shows input x + 20: the right edge is bare
    out = compensated(picture, shift, interpolation=interpolation)
    for plane, original, black in zip(out.planes, picture.planes, picture.black):
        assert plane.dtype == dtype and plane.shape == original.shape
        assert plane[:, -1].max() == black == plane[:, -1].min()
        assert plane[:, 0].min() == original[0, 0]
    assert out.scales == picture.scales and out.black == picture.black


def test_chroma_planes_move_half_as_far():
    picture = yuv420_picture()
    picture.planes[0][:, 32:] = 200
    picture.planes[1][:, 16:] = 200
    out = WarpCompensator(interpolation="nearest").compensate(picture,
                                                              RigidTransform(translation=(8.0, 0.0)))
    assert np.argmax(out.planes[0][0] == 200) == 24 and np.argmax(out.planes[1][0] == 200) == 12


def test_borders_and_zoom():
    frame = make_clip(160, 120, n_frames=1).frame(0)
    shift = RigidTransform(translation=(30.0, 0.0))
    black = compensated(bgr_picture(frame), shift).planes[0]
    replicated = compensated(bgr_picture(frame), shift, ReplicateFill()).planes[0]
    reflected = compensated(bgr_picture(frame), shift, ReflectFill()).planes[0]
    assert not black[:, -10:].any()
    np.testing.assert_array_equal(replicated[:, -1], frame[:, -1])
    np.testing.assert_array_equal(reflected[:, -1], frame[:, -30])
    zoomed = WarpCompensator(framing="zoom", zoom=2.0, interpolation="nearest").compensate(
        bgr_picture(frame), RigidTransform()).planes[0]
    # Zoom 2 about the centre: output pixel (x, y) shows input (x/2 + w/4, y/2 + h/4).
    np.testing.assert_array_equal(zoomed[60, 80], frame[60, 80])
    np.testing.assert_array_equal(zoomed[0, 0], frame[30, 40])


def test_zero_smoother_makes_a_shaken_still_scene_still():
    """The whole single-pass chain (the runner's loop) on a shaken still scene: the zero model
    holds every frame at frame 0's view."""
    clip = make_clip(160, 120, n_frames=20, shake_px=4.0, shake_deg=1.0, seed=8)
    chain = Chain({"features": SiftFeatures(), "clusterer": FuzzyClusterer(),
                   "motion": RigidMotion(), "smoother": KalmanSmoother(
                       mode="causal", model_x="zero", model_y="zero", model_theta="zero"),
                   "compensator": WarpCompensator()}, {"width": 160})
    chain.start(clip.stream())
    stabilizer = Stabilizer(chain)
    reference = clip.video_frame(0).picture.planes[0].astype(float)
    centre = (slice(15, 105), slice(20, 140))
    for index in range(len(clip)):
        (out,) = stabilizer.push(clip.video_frame(index))
        assert out.index == index
        assert np.abs(out.picture.planes[0][centre] - reference[centre]).mean() < 4.0, index
    assert stabilizer.finish() == []


def started(compensator, width=160, height=120, fps=25, crop=None):
    """``compensator`` told the stream's caps, as the runner does before the first frame."""
    from fractions import Fraction

    from stabflow import Caps, VideoStream

    compensator.start(Caps(VideoStream(width, height, Fraction(fps), Fraction(1, 1000),
                                       "yuv420p"), RigidTransform, crop))
    return compensator


def plan(compensator, warps):
    """Plan ``warps`` as the runner does: one at a time, then planned()."""
    for warp in warps:
        compensator.plan(warp)
    compensator.planned()


def planned_zooms(compensator, warps, bus=None):
    """Plan ``warps``, then compensate a frame by each, as a two-pass run does: the zoom each
    frame was given (from the bus, as a run's summary reads it)."""
    frame = np.zeros((120, 160, 3), np.uint8)
    posted = [] if bus is None else bus
    compensator.bus = type("Bus", (), {"post": lambda self, m: posted.append(m)})()
    plan(compensator, warps)
    for warp in warps:
        compensator.compensate(bgr_picture(frame), warp)
    return np.array([m.data["zoom"] for m in posted if hasattr(m, "data")])


def test_needed_zoom_is_the_least_zoom_hiding_the_border():
    from stabflow.warping import border_share, needed_zoom

    warps = [RigidTransform(), RigidTransform(translation=(20.0, 0.0)),
             RigidTransform(rotation=np.radians(3))]
    zooms = needed_zoom([w.params for w in warps], 160, 120)
    assert zooms[0] == 1.0
    assert zooms[1] == pytest.approx(79.5 / 59.5, rel=1e-6)  # the right edge moves in by 20 px
    for warp, zoom in zip(warps, zooms):
        inside = warp(np.array([[-79.5, -59.5], [79.5, -59.5], [79.5, 59.5], [-79.5, 59.5]])
                      / zoom)
        assert np.all(np.abs(inside) <= [79.5 + 1e-6, 59.5 + 1e-6])
        assert border_share(warp, 160, 120) >= 0.0
    assert border_share(warps[0], 160, 120) == 0.0
    assert border_share(warps[1], 160, 120) == pytest.approx(20 / 160, abs=0.01)


def test_needed_zoom_of_affine_warps_is_bisections_worked_out_at_once():
    """Affine warps take the closed form; the same warps with a perspective term too small to
    move a corner (1e-15) take the bisection: the two agree to its precision, to the frames
    needing no zoom and to those needing more than the most."""
    from stabflow.warping import needed_zoom

    rng = np.random.default_rng(3)
    warps = np.stack([SimilarityTransform(scale=np.exp(rng.normal(0, 0.05)),
                                          rotation=rng.normal(0, 0.05),
                                          translation=rng.normal(0, 15, 2)).params
                      for _ in range(2000)])
    warps[0] = np.eye(3)
    warps[1, :2, 2] = (200.0, 0.0)  # the centre maps outside: no zoom hides the border
    projective = warps.copy()
    projective[:, 2, 0] = 1e-15
    closed, bisected = needed_zoom(warps, 160, 120), needed_zoom(projective, 160, 120)
    assert closed[0] == 1.0 and np.isinf(closed[1])
    assert np.array_equal(closed == 1.0, bisected == 1.0)
    assert np.array_equal(np.isinf(closed), np.isinf(bisected))
    finite = np.isfinite(closed)
    assert np.count_nonzero(finite & (closed > 1.0)) > 1000
    np.testing.assert_allclose(closed[finite], bisected[finite], rtol=1e-9)


def test_auto_framing_zooms_once_for_the_whole_clip_and_shows_no_border():
    frame = make_clip(160, 120, n_frames=1).frame(0)
    compensator = started(WarpCompensator(framing="auto", max_crop=0.3))
    assert compensator.lookahead is None  # it needs every warp first
    warps = [RigidTransform(translation=(dx, 0.0)) for dx in (0.0, 5.0, -12.0, 3.0)]
    posted = []
    compensator.bus = type("Bus", (), {"post": lambda self, m: posted.append(m)})()
    plan(compensator, warps)
    for warp in warps:
        out = compensator.compensate(bgr_picture(frame), warp).planes[0]
        assert out[:, :3].any() and out[:, -3:].any()  # no black border on either side
    zooms = {m.data["zoom"] for m in posted}
    assert len(zooms) == 1 and zooms.pop() == pytest.approx(79.5 / 67.5, rel=1e-6)
    assert max(m.data["border"] for m in posted) < 1e-3


def test_auto_framing_with_a_crop_aware_smoother_takes_its_window_as_the_budget():
    compensator = started(WarpCompensator(framing="auto", max_crop=0.3), crop=0.1)
    assert compensator.lookahead is None
    zooms = planned_zooms(compensator, [RigidTransform(translation=(2.0, 0.0))] * 3)
    assert zooms == pytest.approx([79.5 / 77.5] * 3)  # the need, not the window
    again = started(WarpCompensator(framing="auto", max_crop=0.3), crop=0.1)
    zooms = planned_zooms(again, [RigidTransform(translation=(30.0, 0.0))])
    assert zooms == pytest.approx([1 / 0.9])  # capped by the window


def test_max_crop_under_a_crop_window_caps_the_zoom_and_leaves_the_rest_to_the_fill():
    """Unset, the crop window is the budget; set below it, the zoom stops at max_crop and what
    the window's corrections uncover beyond it is the fill's (a run's --set on a preset with a
    crop window, which used to be ignored); set above it, the window still bounds it."""
    warps = [RigidTransform(translation=(12.0, 0.0))] * 3  # needs 1 - 67.5 / 79.5: 15 %
    for max_crop, expected_zoom, bordered in ((None, 79.5 / 67.5, False),
                                               (0.05, 1 / 0.95, True), (0.3, 79.5 / 67.5, False)):
        posted = []
        compensator = started(WarpCompensator(framing="auto", max_crop=max_crop), crop=0.2)
        zooms = planned_zooms(compensator, warps, bus=posted)
        assert zooms == pytest.approx([expected_zoom] * 3, rel=1e-6), max_crop
        borders = [m.data["border"] for m in posted if hasattr(m, "data")]
        assert (min(borders) > 0.01) == bordered, (max_crop, borders)
        # Beyond a max_crop chosen under the window the fill takes over by design: a note.
        said = [(type(m).__name__, m.text) for m in posted if hasattr(m, "text")]
        assert said == ([("Note", "3 of 3 frames need more than max_crop 0.05 (up to 0.151, "
                          "within the crop window 0.2); their borders are left to the fill")]
                        if bordered else []), said


def test_adaptive_framing_follows_the_need_at_a_limited_rate_and_a_budget_warns():
    compensator = started(WarpCompensator(framing="adaptive", zoom_rate=0.25, max_crop=0.2),
                          fps=25)
    warps = [RigidTransform()] * 20 + [RigidTransform(translation=(10.0, 0.0))] + \
        [RigidTransform()] * 20 + [RigidTransform(translation=(60.0, 0.0))]
    posted = []
    zooms = planned_zooms(compensator, warps, posted)
    from stabflow.warping import needed_zoom
    needed = needed_zoom(np.stack([w.params for w in warps]), 160, 120)
    budget = 1 / 0.8
    assert np.all(zooms >= np.minimum(needed, budget) - 1e-9)
    # zooms are float32: the rate holds to their precision
    assert np.all(np.abs(np.diff(np.log(zooms))) <= -np.log(1 - 0.25 / 25) + 1e-6)
    assert zooms[0] == pytest.approx(1.0) and zooms.max() == pytest.approx(budget)
    (warning,) = [m for m in posted if hasattr(m, "text")]
    assert "1 of 42 frames need more than max_crop 0.2" in warning.text


def test_adaptive_zooms_over_a_long_clip_are_the_whole_clips_envelope_auto_its_largest():
    # Longer than auto's planning batches; adaptive reads only its lookahead of needs ahead.
    from chain_support import zoom_envelope
    from stabflow.warping import PLAN_BATCH, needed_zoom

    rng = np.random.default_rng(5)
    warps = [RigidTransform(rotation=rng.normal() * 0.01, translation=rng.normal(size=2) * 8)
             for _ in range(2 * PLAN_BATCH + 300)]
    compensator = started(WarpCompensator(framing="adaptive", max_crop=0.2, zoom_rate=0.5))
    assert compensator.lookahead == 12  # frames to rise to 1 / 0.8 at 2 % a frame
    zooms = planned_zooms(compensator, warps)
    needed = needed_zoom(np.stack([w.params for w in warps]), 160, 120)
    np.testing.assert_allclose(zooms, zoom_envelope(needed, 0.2, 0.5 / 25), rtol=1e-6)
    assert np.all(zooms >= np.minimum(needed, 1 / 0.8) - 1e-12)
    auto = planned_zooms(started(WarpCompensator(framing="auto", max_crop=0.2)), warps)
    np.testing.assert_allclose(auto, min(needed.max(), 1 / 0.8), rtol=1e-6)


def test_window_framing_hides_the_smoothers_crop_window_in_one_pass():
    from stabflow.errors import StageError

    with pytest.raises(StageError, match="framing: window needs a crop-aware smoother"):
        started(WarpCompensator(framing="window"))
    compensator = started(WarpCompensator(framing="window"), crop=0.08)
    assert compensator.lookahead == 0  # no first pass
    frame = make_clip(160, 120, n_frames=1).frame(0)
    posted = []
    compensator.bus = type("Bus", (), {"post": lambda self, m: posted.append(m)})()
    # A correction at the edge of the window (4 % of the pixel-centre extent, ±(W - 1) / 2, each
    # way: smoothing.CropWindow's limit) shows no border.
    for warp in (RigidTransform(), RigidTransform(translation=(0.04 * 159, -0.04 * 119))):
        out = compensator.compensate(bgr_picture(frame), warp).planes[0]
        assert out[:, :2].any() and out[:, -2:].any() and out[:2].any() and out[-2:].any()
    assert {round(m.data["crop"], 6) for m in posted} == {0.08}
    assert max(m.data["border"] for m in posted) == 0.0


def test_show_draws_the_scene_green_and_each_moving_object_in_a_cluster_colour(tmp_path):
    """vid.stab's show=1: the analysis drawn on the input frames, coloured by cluster."""
    import av

    from media import write_clip
    from stabflow import Pipeline
    from stabflow_plugins.show import ESTIMATE_BGR, OTHER_BGR

    clip = make_clip(320, 240, 12, shake_px=2.0, shake_deg=0.0, objects=2, object_area=0.25,
                     seed=4)
    source = tmp_path / "in.mp4"
    write_clip(source, n_frames=len(clip), frames=list(clip.frames()), vfr=False, audio=None,
               width=320, height=240, rate=30)

    def frame(path, index=6):
        with av.open(str(path)) as container:
            return [f.to_ndarray(format="bgr24") for f in container.decode(video=0)][index]

    stabilized = tmp_path / "warp.mp4"  # what show draws on with warp: true
    Pipeline.from_yaml(None, overrides=["compensator=warp", "compensator.framing=none"]).run(
        source, stabilized)
    objects = clip.object_mask(6)
    for warp in (False, True):
        target = tmp_path / f"show_{warp}.mp4"
        summary = Pipeline.from_yaml(None, overrides=["compensator=show",
                                                      f"compensator.warp={str(warp).lower()}",
                                                      "compensator.framing=none"]).run(source,
                                                                                      target)
        assert summary.frames == len(clip)
        shown = frame(target).astype(int)
        drawn = np.abs(shown - frame(stabilized if warp else source).astype(int)).sum(axis=2) > 90

        def painted(bgr):
            return drawn & (np.linalg.norm(shown - np.array(bgr), axis=2) < 80)

        green = painted(ESTIMATE_BGR)
        others = np.logical_or.reduce([painted(bgr) for bgr in OTHER_BGR])
        assert green.sum() > 500 and others.sum() > 300, (warp, green.sum(), others.sum())
        if not warp:  # on the input, where the objects' masks are
            assert (green & objects).sum() < 0.02 * green.sum(), "no object drawn as the scene"
            assert (others & objects).sum() > 300, "the objects drawn in their clusters' colours"


def test_show_colours_the_estimates_cluster_green_and_unclustered_matches_red():
    from stabflow_plugins.show import ESTIMATE_BGR, NO_CLUSTER_BGR, OTHER_BGR, colours

    groups = np.array([2, 2, 2, 0, 0, 1, -1])
    used = np.array([True, True, False, True, False, False, False])
    assert colours(groups, used) == [ESTIMATE_BGR] * 3 + [OTHER_BGR[0]] * 2 + [OTHER_BGR[1],
                                                                             NO_CLUSTER_BGR]


def test_eq9_as_printed_rotates_and_shifts_by_the_differences_of_pose_and_desired():
    """Pose: θ = 0.1 rad, d = (10, 0) px; desired: θ = 0, d = (8, 0). Eq. (9) as printed takes
    θ_k = 0.1, d_k = (2, 0): the output at x̂ shows the input at R(0.1) x̂ + (2, 0). Composed,
    pose ∘ desired⁻¹ shifts by (10 - 8 cos 0.1, -8 sin 0.1) = (2.04, -0.80): the same to first
    order, 0.8 px apart here."""
    from stabflow.geometry import RigidTransform
    from stabflow_plugins.warp import WarpCompensator

    pose = RigidTransform(rotation=0.1, translation=(10.0, 0.0))
    desired = RigidTransform(rotation=0.0, translation=(8.0, 0.0))
    printed = WarpCompensator(correction="printed").correction(pose, desired)
    composed = WarpCompensator().correction(pose, desired)
    np.testing.assert_allclose(printed.vector, [2.0, 0.0, 0.1])
    np.testing.assert_allclose(composed.vector, [10 - 8 * np.cos(0.1), -8 * np.sin(0.1), 0.1])


def test_a_pipeline_compensates_by_eq9_as_printed_when_asked(clip, tmp_path):
    """correction: printed reaches the chain's warps; a path that is not rigid is refused."""
    from stabflow import Pipeline

    printed = Pipeline.from_yaml(None, overrides=["compensator.correction=printed",
                                                  "compensator.framing=none", "fill=black"])
    assert printed.run(clip, tmp_path / "printed.mp4").frames == 24
    similarity = Pipeline.from_yaml(None, overrides=["compensator.correction=printed",
                                                     "motion=similarity", "smoother=gaussian"])
    with pytest.raises(StabflowError, match=r"correction: printed is eq. \(9\), for a path of "
                                            r"x, y and θ; the motion model's is similarity"):
        similarity.run(clip, tmp_path / "similarity.mp4")
    assert not (tmp_path / "similarity.mp4").exists()
