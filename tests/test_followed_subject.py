"""A followed subject (in every frame, near the centre, not sharing the camera's shake) must not
become the camera's motion: features are spread over the frame and every cell of the frame votes
once when the camera's cluster is chosen. Scored against the true camera path of the scene."""

from __future__ import annotations

import numpy as np
import pytest

from stabflow import Exclusion
from stabflow.features import cell_weights, grid_cells, spread
from stabflow.synthetic import make_clip, trajectory_error

from chain_support import analyse, default_analysis

CAMERA = {"still": {}, "pan": {"pan_px_per_frame": (0.5, 0.125)}, "sway": {"sway_px": 5.0}}


@pytest.mark.parametrize("area, busy, contrast, camera", [
    (0.05, True, 1.0, "still"),
    (0.25, True, 1.0, "pan"),
    (0.05, True, 0.33, "sway"),
    (0.05, False, 0.33, "pan"),
    (0.1, True, 0.33, "still"),
    (0.1, False, 0.33, "sway"),
    (0.25, False, 0.33, "pan"),
    (0.25, True, 0.33, "still"),
])
def test_the_scene_not_the_subject_is_measured(area, busy, contrast, camera):
    """160x120, 3 px and 1° of shake, background contrast 1 or ⅓: the strongest-500 features
    with trust alone (``grid: 0``, ``scene_grid: 0``) measured the subject on every weak case
    (6 to 21 px of path error)."""
    clip = make_clip(160, 120, 30, shake_px=3.0, shake_deg=1.0, subject_area=area,
                     subject_busy=busy, background_contrast=contrast, seed=3, **CAMERA[camera])
    _, path = analyse(clip)
    error_px, error_deg = trajectory_error(path, clip.poses)
    assert error_px < 0.3 and error_deg < 0.2, (error_px, error_deg)


def test_the_subject_is_in_every_frame_and_holds_still():
    clip = make_clip(160, 120, 20, subject_area=0.1, seed=1)
    covered = [clip.object_mask(index).mean() for index in (0, 19)]
    assert all(0.07 < share < 0.13 for share in covered)
    # The subject stays put in the frame while the scene shakes: frame-fixed.
    centre = [np.argwhere(clip.object_mask(index)).mean(axis=0) for index in (0, 19)]
    assert np.linalg.norm(centre[1] - centre[0]) < 0.15 * 160


def test_weakened_background_has_less_contrast():
    strong = make_clip(160, 120, 2, seed=1).frame(0).std()
    weak = make_clip(160, 120, 2, seed=1, background_contrast=0.33).frame(0).std()
    assert weak < 0.45 * strong


def test_spread_keeps_a_quota_in_every_cell():
    rng = np.random.default_rng(0)
    # 400 strong points crowded in one corner cell, 40 weak ones over the rest of the frame.
    crowded = rng.uniform(-50, -30, (400, 2))
    scattered = rng.uniform(-50, 50, (40, 2))
    points = np.vstack([crowded, scattered])
    strength = np.concatenate([np.full(400, 10.0), np.full(40, 1.0)])
    kept = spread(points, strength, 100, 100, 80, 4)
    assert len(kept) == 80 and len(set(kept)) == 80
    cells = grid_cells(points[kept], 100, 100, 4)
    assert len(np.unique(cells)) >= 12  # the weak points' cells are represented
    assert np.count_nonzero(kept >= 400) >= 30
    # No grid: the strongest frame-wide, which are all in the crowded corner.
    assert np.all(spread(points, strength, 100, 100, 80, 0) < 400)


def test_cell_weights_give_each_cell_one_vote():
    points = np.array([[-40.0, -40.0]] * 9 + [[40.0, 40.0]])
    weights = cell_weights(points, np.ones(10), 100, 100, 2)
    assert weights[:9].sum() == pytest.approx(1.0) and weights[9] == pytest.approx(1.0)
    assert np.array_equal(cell_weights(points, np.ones(10), 100, 100, 0), np.ones(10))


# -- regions the user excludes -----------------------------------------------------------------

def test_an_excluded_region_is_never_used_for_motion():
    """A burned-in overlay (frame-fixed, textured, 30 % of the frame) over a weak scene: the
    chain follows the overlay unless the region it covers is excluded."""
    clip = make_clip(160, 120, 30, shake_px=3.0, shake_deg=1.0, subject_area=0.3, seed=3,
                     background_contrast=0.33)
    _, followed = analyse(clip)
    box = np.argwhere(np.any([clip.object_mask(index) for index in range(len(clip))], axis=0))
    (top, left), (bottom, right) = box.min(axis=0), box.max(axis=0) + 1
    region = [left / 160, top / 120, (right - left) / 160, (bottom - top) / 120]
    _, excluded = analyse(clip, analysis=default_analysis(exclude=Exclusion([region])))
    assert trajectory_error(followed, clip.poses)[0] > 2.0
    assert trajectory_error(excluded, clip.poses)[0] < 0.3


def test_an_exclusion_mask_covers_what_its_light_pixels_cover():
    mask = np.zeros((10, 20), bool)
    mask[:5, 10:] = True  # the top-right quarter
    exclusion = Exclusion([[0.0, 0.5, 0.25, 0.5]], mask)
    points = np.array([[30.0, -20.0], [-30.0, -20.0], [-30.0, 20.0], [30.0, 20.0]])
    assert exclusion.covers(points, 100, 60).tolist() == [True, False, True, False]


def test_a_pipeline_excludes_what_analysis_exclude_names(tmp_path, clip):
    """End to end, through ``--set``: excluding the left half leaves the motion to the right
    half; excluding the whole frame leaves nothing to measure, so every frame is weak."""
    from stabflow import Pipeline

    runs = {}
    for label, region in (("none", "[]"), ("half", "[[0, 0, 0.5, 1]]"), ("all", "[[0, 0, 1, 1]]")):
        pipeline = Pipeline.from_yaml(None, overrides=[f"analysis.exclude={region}"])
        runs[label] = pipeline.run(clip, tmp_path / f"{label}.mp4")
    assert runs["none"].weak_frames == runs["half"].weak_frames == 0
    assert runs["all"].weak_frames == runs["all"].frames - 1
    assert np.abs(runs["half"].path - runs["none"].path).max() < 1.0


def test_the_output_holds_the_scene_still_behind_a_followed_subject(tmp_path):
    """End to end, scored as the benchmark scores it: each output frame registered to the clean
    rendering of the scene (no shake, no subject) on background pixels only. Following the
    subject would leave the scene all its shake; the benchmark holds the absolute target
    (0.5 px) on near-lossless 640x360 clips, where this clip's encoding and size leave a floor
    of about 0.2 px."""
    import dataclasses

    from bench.metrics import background_residual
    from media import write_clip
    from stabflow import Pipeline

    clip = make_clip(320, 180, 60, shake_px=4.0, shake_deg=0.3, subject_area=0.1, seed=6,
                     background_contrast=0.33)
    source, target = tmp_path / "follow.mp4", tmp_path / "stable.mp4"
    write_clip(source, n_frames=len(clip), frames=list(clip.frames()), vfr=False, audio=None,
               width=320, height=180, rate=30)
    Pipeline.from_yaml(None).run(source, target)
    clean = dataclasses.replace(clip, poses=clip.intended, objects=[])
    boxes = []
    for index in range(len(clip)):
        rows, columns = np.nonzero(clip.object_mask(index))
        boxes.append([(columns.min(), rows.min(), columns.max() + 1, rows.max() + 1)])
    before = background_residual(source, clean, boxes, clip.fps)
    after = background_residual(target, clean, boxes, clip.fps)
    assert before > 4.0 and after < 0.2 * before, (before, after)


def test_the_smoother_alone_part_of_the_background_residual_removes_the_intended_motion():
    """``bench.metrics.path_residual`` scores a desired path against the intended one: the
    intended sway itself, which the bench's 1-second jitter measure counts, scores 0; the
    shaken path (i.i.d. 4 px per axis) scores that shake, less the part the 1-second average
    keeps (a thirty-first of its variance at 30 fps)."""
    from bench.metrics import path_residual
    from stabflow.metrics import jitter

    clip = make_clip(640, 360, 150, shake_px=4.0, shake_deg=1.0, sway_px=40.0, seed=8)
    assert jitter(clip.intended, clip.fps)[0] > 2.0
    assert path_residual(clip.intended, clip.intended, clip.fps) < 1e-9
    expected = 4.0 * np.sqrt(2 * (1 - 1 / 31))
    assert abs(path_residual(clip.poses, clip.intended, clip.fps) - expected) < 0.1 * expected
