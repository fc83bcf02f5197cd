"""Fills: what the output shows where the compensated frame does not reach, through the chain
a run uses (:meth:`stabflow.Chain.compensate`, :class:`stabflow.engine.chain.Renderer`)."""

from __future__ import annotations

import dataclasses
from fractions import Fraction

import numpy as np
import pytest

import stabflow
from stabflow import Chain, Frame, Picture, RigidTransform
from stabflow.engine.chain import Renderer
from stabflow.synthetic import MovingObject, make_clip
from stabflow_plugins.fills import BlurFill, KeepFill, MosaicFill, ReplicateFill
from stabflow_plugins.warp import WarpCompensator
from stages_for_tests import Still

TICK = Fraction(1, 25)


def yuv420_picture(width=64, height=48, luma=100, chroma=90):
    chroma_plane = np.full((height // 2, width // 2), chroma, np.uint8)
    planes = [np.full((height, width), luma, np.uint8), chroma_plane, chroma_plane.copy()]
    return Picture(planes, [(1.0, 1.0), (0.5, 0.5), (0.5, 0.5)], width, height, [16, 128, 128])


def grey(frame) -> Picture:
    return Picture([frame], [(1.0, 1.0)], frame.shape[1], frame.shape[0], [0.0])


def compensated(pictures_and_warps, fill, bus=None) -> list[Picture]:
    """Each (picture, warp) through the warp compensator and ``fill``, in order."""
    chain = Chain({"compensator": WarpCompensator(), "fill": fill}, bus=bus)
    return [chain.compensate(Frame(index, index, TICK, picture), warp)
            for index, (picture, warp) in enumerate(pictures_and_warps)]


def test_keep_fills_uncovered_areas_from_the_previous_output():
    first, second = yuv420_picture(luma=100, chroma=90), yuv420_picture(luma=150, chroma=60)
    posted, messages = [], stabflow.bus.Bus()
    messages.subscribe(lambda m: posted.append(m) if m.source == "fill" else None,
                       stabflow.bus.StageData)
    still, moved = compensated([(first, RigidTransform()),
                                (second, RigidTransform(translation=(20.0, 0.0)))], KeepFill(),
                               messages)
    # what came from another frame (the previous output) is reported as filled: 20 of 64 columns
    assert [(m.frame, round(m.data["filled"], 4)) for m in posted] == [(1, round(20 / 64, 4))]
    assert still.planes[0].min() == 100  # nothing uncovered, nothing kept
    luma, chroma = moved.planes[0], moved.planes[1]
    assert (luma[:, :40] == 150).all() and (luma[:, -20:] == 100).all()  # right edge: kept
    assert (chroma[:, :20] == 60).all() and (chroma[:, -10:] == 90).all()
    assert first.planes[0].min() == 100 and second.planes[0].min() == 150  # inputs untouched


@pytest.mark.parametrize("vector", [(3.3, -2.7, np.radians(2.0)), (-12.0, 8.0, np.radians(-5.0)),
                                    (4.0, 4.0, np.radians(60.0)), (200.0, 0.0, 0.0)])
def test_keep_shows_the_previous_output_exactly_where_the_input_is_missing(vector):
    import cv2

    rng = np.random.default_rng(1)
    textured = [rng.integers(0, 256, plane.shape, np.uint8)
                for plane in yuv420_picture(160, 120).planes]
    first = Picture([rng.integers(0, 256, p.shape, np.uint8) for p in textured],
                    [(1.0, 1.0), (0.5, 0.5), (0.5, 0.5)], 160, 120, [16, 128, 128])
    second = Picture(textured, first.scales, 160, 120, first.black)
    warp = RigidTransform.from_vector(vector)
    previous, out = compensated([(first, RigidTransform()), (second, warp)], KeepFill())
    flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
    for plane, kept, result, (sx, sy) in zip(second.planes, previous.planes, out.planes,
                                             second.scales):
        matrix = warp.to_pixels(160, 120, sx, sy)[:2]
        h, w = plane.shape
        # OpenCV's transparent border is the reference (it only differs in rounding, by 1 level).
        reference = cv2.warpAffine(plane, matrix, (w, h), dst=kept.copy(), flags=flags,
                                   borderMode=cv2.BORDER_TRANSPARENT)
        ys, xs = np.mgrid[0:h, 0:w]
        src_x = matrix[0, 0] * xs + matrix[0, 1] * ys + matrix[0, 2]
        src_y = matrix[1, 0] * xs + matrix[1, 1] * ys + matrix[1, 2]
        # A chroma sample is uncovered where any luma pixel it spans is: two of them near it.
        near_outline = np.minimum.reduce([abs(src_x), abs(src_x - (w - 1)), abs(src_y),
                                          abs(src_y - (h - 1))]) < (1.5 if sx == 1 else 2.5)
        inside = (src_x >= 0) & (src_x <= w - 1) & (src_y >= 0) & (src_y <= h - 1)
        assert (~inside).any()
        away = ~near_outline
        assert np.abs(result.astype(int) - reference)[away].max() <= 1
        assert (result[away & ~inside] == kept[away & ~inside]).all()


def test_blur_fills_the_uncovered_edge_with_picture_not_black():
    frame = make_clip(160, 120, n_frames=1).frame(0)
    shift = RigidTransform(translation=(30.0, 0.0))
    (blurred,) = compensated([(grey(frame[..., 1]), shift)], BlurFill())
    (replicated,) = compensated([(grey(frame[..., 1]), shift)], ReplicateFill())
    blurred, replicated = blurred.planes[0], replicated.planes[0]
    np.testing.assert_array_equal(blurred[:, :120], replicated[:, :120])  # covered: untouched
    edge = blurred[:, -25:].astype(float)
    assert edge.min() > 0  # filled with picture, not black
    # smoother than the stretched streaks it replaces
    assert np.abs(np.diff(edge, axis=0)).mean() < np.abs(
        np.diff(replicated[:, -25:].astype(float), axis=0)).mean()


class Recording(stabflow.Fill):
    """A third-party fill: paints what is uncovered one grey level, and records what it saw."""

    name, description = "recording", "paints the uncovered pixels 77; records the neighbours"
    properties = (stabflow.Property("window", int, 3, "frames each side", minimum=0),)

    def __init__(self, **props):
        super().__init__(**props)
        self.seen: dict[int, list[int]] = {}

    def start(self, caps) -> None:
        super().start(caps)
        self.window = self.props["window"]

    def fill(self, picture, around):
        self.seen[around.index] = [n.index for n in around.neighbours]
        if picture.uncovered is None:
            return picture
        planes = [np.where(picture.uncovered, 77, plane).astype(plane.dtype)
                  for plane in picture.planes]
        return dataclasses.replace(picture, planes=planes, uncovered=None)


def still_scene(n_frames=30, shake_px=6.0, objects=0, seed=2, **options):
    """A shaken still scene, and its rendering at frame 0's view without objects: what a
    still camera there would have filmed of the background."""
    clip = make_clip(160, 120, n_frames, shake_px=shake_px, shake_deg=1.0, objects=objects,
                     seed=seed, **options)
    clean = dataclasses.replace(clip, poses=np.zeros_like(clip.poses), objects=[])
    return clip, clean


def rendered(clip, fill, reliable=None) -> tuple[list[Frame], Renderer]:
    """The clip rendered through the warp and ``fill`` with its true camera path, held still at
    frame 0's view (the chain a run drives, given the truth instead of the analysis)."""
    chain = Chain({"smoother": Still(), "compensator": WarpCompensator(), "fill": fill})
    chain.start(clip.stream())
    camera = chain.camera()
    for index, pose in enumerate(clip.poses):
        camera.push(pose, True if reliable is None else reliable[index])
    camera.finish()
    renderer = Renderer(chain, camera)
    out = []
    for index in range(len(clip)):
        out += renderer.push(clip.video_frame(index))
        assert renderer.held <= 3 * renderer.window + 1  # memory flat with length
    return out + renderer.finish(), renderer


def test_a_third_party_fill_gets_the_uncovered_pixels_and_the_frames_around_on_one_path():
    clip, _ = still_scene(n_frames=20)
    cut = 12  # the motion into frame 12 is unreliable (a cut): the window ends there
    recording = Recording(window=3)
    out, _ = rendered(clip, recording, reliable=[index != cut for index in range(20)])
    assert [frame.index for frame in out] == list(range(20))
    assert recording.seen[0] == [1, 2, 3]  # the first frame: the future only
    assert recording.seen[19] == [18, 17, 16]  # the last: the past only
    assert recording.seen[5] == [4, 6, 3, 7, 2, 8]  # nearest first
    assert recording.seen[11] == [10, 9, 8]  # never across the cut
    assert recording.seen[12] == [13, 14, 15]
    painted = [frame for frame in out if (frame.picture.planes[0] == 77).any()]
    assert len(painted) >= 15  # a shaken clip held still leaves borders in most frames


def test_keep_never_shows_the_scene_before_a_cut():
    """Across a scene cut (the motion into frame 12 unreliable) the previous output is another
    scene: the first frame after it keeps its stretched edge, as the clip's first frame would,
    and the frame after that keeps from it again."""
    clip, _ = still_scene(n_frames=16)
    other, _ = still_scene(n_frames=16, seed=9)
    before = clip.frame
    clip.frame = lambda index: before(index) if index < 12 else other.frame(index)
    reliable = [index != 12 for index in range(16)]
    kept, _ = rendered(clip, KeepFill(), reliable)
    stretched, _ = rendered(clip, ReplicateFill(), reliable)
    uncovered = [WarpCompensator().compensate(clip.video_frame(index).picture,
                                              RigidTransform.from_vector(clip.poses[index])
                                              ).uncovered for index in range(16)]
    assert uncovered[12] is not None and uncovered[12].mean() > 0.01
    np.testing.assert_array_equal(kept[12].picture.planes[0], stretched[12].picture.planes[0])
    for index in (11, 13):  # kept from the frame before, which is of the same scene
        mask = uncovered[index]
        assert mask is not None and mask.mean() > 0.01
        assert (kept[index].picture.planes[0] != stretched[index].picture.planes[0])[mask].mean() \
            > 0.5


def border_errors(clip, clean, fill) -> tuple[list[float], list[float], Renderer]:
    """Per frame with a border away from the frame's edges (what no frame of the clip ever
    saw is left out): the mean luma error of ``fill``'s output there against the clean
    rendering, and the border's share."""
    filled, renderer = rendered(clip, fill)
    errors, shares = [], []
    for index in range(len(clip)):
        picture = WarpCompensator().compensate(clip.video_frame(index).picture,
                                               RigidTransform.from_vector(clip.poses[index]))
        if picture.uncovered is None:
            continue
        band = picture.uncovered.copy()
        band[:3], band[-3:], band[:, :3], band[:, -3:] = False, False, False, False
        if not band.any():
            continue
        truth = clean.video_frame(index).picture.planes[0].astype(float)
        errors.append(np.abs(filled[index].picture.planes[0] - truth)[band].mean())
        shares.append(band.mean())
    return errors, shares, renderer


def test_mosaic_fills_the_border_from_the_neighbours_as_the_scene_is():
    """Held still at frame 0's view with its true path, the full-frame output's border shows
    the scene as the clean rendering does; the blur fill only guesses it."""
    clip, clean = still_scene()
    errors, shares, _ = border_errors(clip, clean, MosaicFill(window=1.0))
    guesses, _, _ = border_errors(clip, clean, BlurFill())
    assert len(errors) >= 20 and np.mean(shares) > 0.03
    assert np.median(errors) < 1.5 and np.median(errors) < 0.1 * np.median(guesses)


def test_a_mosaic_working_at_half_size_holds_half_size_neighbours_and_still_fills():
    """``detail`` half the short side: the window's frames are held at half size (a quarter of
    the bytes), the border composed there and scaled up, close to the scene still."""
    clip, clean = still_scene()
    mosaic = MosaicFill(window=1.0, detail=60)
    errors, _, renderer = border_errors(clip, clean, mosaic)
    assert mosaic.reduction == 2
    held = renderer._kept[-1].picture
    assert held.planes[0].shape == (60, 80) and held.scales[0] == (0.5, 0.5)
    guesses, _, _ = border_errors(clip, clean, BlurFill())
    assert np.median(errors) < 4.0 and np.median(errors) < 0.25 * np.median(guesses)


def ghosts(fill) -> list[int]:
    """Per frame with a border: the pixels of it that show a moving object's texture where,
    at that frame's own time, neither the object nor a bright part of the scene is. The object
    crosses the top edge, where the border is, faster than its size every four frames, and
    moves with the shaken frame, not with the scene."""
    import cv2

    clip, clean = still_scene(n_frames=30, shake_px=8.0, seed=4)
    texture = np.random.default_rng(0).integers(200, 256, (30, 30, 3), np.uint8)
    mover = MovingObject(texture, np.full((30, 30), 255, np.uint8), np.array([-90.0, -50.0]),
                         np.array([7.0, 0.0]))
    clip.objects = [mover]
    filled, _ = rendered(clip, fill)
    found = []
    for index in range(len(clip)):
        pose = RigidTransform.from_vector(clip.poses[index])
        picture = WarpCompensator().compensate(clip.video_frame(index).picture, pose)
        if picture.uncovered is None:
            continue
        # Where the object is at this frame's time (all of it, also outside the frame), in the
        # output (frame 0's view), with a margin for interpolation.
        centre = mover.start + mover.velocity * index
        corners = centre + np.array([[-15, -15], [15, -15], [15, 15], [-15, 15]])
        at = np.zeros(picture.uncovered.shape, np.uint8)
        cv2.fillConvexPoly(at, np.rint(pose.inverse(corners) + [79.5, 59.5]).astype(np.int32), 1)
        band = picture.uncovered & ~(cv2.dilate(at, np.ones((5, 5), np.uint8)) > 0)
        band[:3], band[-3:], band[:, :3], band[:, -3:] = False, False, False, False
        bright = filled[index].picture.planes[0][band] > 200
        scene = clean.video_frame(index).picture.planes[0][band] > 200
        found.append(np.count_nonzero(bright & ~scene))
    return found


def test_mosaic_does_not_paste_a_moving_object_into_the_border():
    """The median of the neighbours leaves out an object seen by a few of them: a fraction of
    what the previous output (keep) pastes."""
    kept, mosaic = ghosts(KeepFill()), ghosts(MosaicFill(window=1.0))
    assert len(mosaic) >= 20 and sum(kept) > 200
    assert sum(mosaic) < 0.25 * sum(kept), (sum(mosaic), sum(kept))


def test_a_full_frame_run_through_the_cli_reports_the_filled_share(tmp_path, write_pipeline):
    """``framing: none`` with the mosaic: a full-frame output, its summary saying how much came
    from other frames; a memory budget too small for the window says what it held."""
    from media import probe, write_clip

    clip, _ = still_scene(n_frames=24, shake_px=6.0)
    source = tmp_path / "in.mp4"
    write_clip(source, n_frames=24, frames=list(clip.frames()), vfr=False, audio="aac")
    pipeline = stabflow.Pipeline.from_yaml(None, overrides=[
        "compensator.framing=none", "fill=mosaic", "smoother.max_crop=0.2"])
    summary = pipeline.run(source, tmp_path / "out.mp4")
    assert summary.frames == 24 and len(probe(tmp_path / "out.mp4")["pts"]) == 24
    assert summary.crop["max"] == 0.0 and summary.border["max"] > 0.02
    assert 0.02 < summary.filled["max"] <= summary.border["max"]
    assert "filled from other frames up to" in summary.line()
    small = pipeline.run(source, tmp_path / "small.mp4", **{"analysis.memory": 0.5})
    (warning,) = [w for w in small.warnings if w.startswith("stages.fill: holds")]
    assert "analysis.memory (0.5 MiB)" in warning and small.frames == 24
