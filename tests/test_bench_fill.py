"""The benchmark's fill measure (bench/fill.py, issue 20): band and centre PSNR against a
generated clip's clean scene, with a known answer on tiny frames (160x120), the objects' boxes
left out, registration of a shaken frame back to the clean one, the fill mask, the spliced
(scene-cut) and border-crossing clips, and the report's fill table."""

from __future__ import annotations

import dataclasses
import math
import sys
from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench import clips, fill, report  # noqa: E402
from bench import run as bench_run  # noqa: E402
from stabflow.synthetic import make_clip  # noqa: E402

W, H = 160, 120


def luma(bgr: np.ndarray) -> np.ndarray:
    """Limited-range BT.601 luma, uint8: what decoding the encoded generated frame gives."""
    grey = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY).astype(np.float32)
    return np.clip(16 + grey * 219 / 255 + 0.5, 0, 255).astype(np.uint8)


def db(mse: float) -> float:
    return 10 * math.log10(255.0 ** 2 / mse)


@pytest.fixture(scope="module")
def shaky():
    """A still camera shaking 3 px and 1° (no objects), 4 frames."""
    return make_clip(W, H, 4, shake_px=3.0, shake_deg=1.0, seed=3)


def test_the_band_and_the_centre_are_where_the_spec_says():
    band, centre = fill.regions(H, W)
    ring = round(0.08 * H)  # 8 % of the short side: 10 px
    assert ring == 10
    assert band[:ring].all() and band[:, :ring].all() and band[-ring:].all() \
        and band[:, -ring:].all()
    assert not band[ring: H - ring, ring: W - ring].any()
    assert band.sum() == W * H - (W - 2 * ring) * (H - 2 * ring)
    assert centre.sum() == 96 * 72  # the central 60 % of each dimension
    assert centre[H // 2, W // 2] and not centre[:24].any() and not centre[:, :32].any()


def test_a_band_corrupted_by_a_known_amount_gives_the_known_gap():
    rng = np.random.default_rng(0)
    clean = rng.integers(40, 200, (H, W)).astype(np.uint8)
    band, centre = fill.regions(H, W)
    shown = clean.astype(np.int16)
    shown[band] += 10  # MSE 100 in the band
    shown[centre] += 2  # MSE 4 in the centre
    band_db, centre_db = fill.band_psnr(shown.astype(np.uint8), clean)
    assert band_db == pytest.approx(db(100), abs=1e-6)
    assert centre_db == pytest.approx(db(4), abs=1e-6)
    assert band_db - centre_db == pytest.approx(-10 * math.log10(25), abs=1e-6)  # -13.98 dB
    assert fill.band_psnr(clean, clean) == (fill.MAX_DB, fill.MAX_DB)  # identical: no infinity


def test_the_boxes_left_out_are_really_left_out():
    rng = np.random.default_rng(1)
    clean = rng.integers(40, 200, (H, W)).astype(np.uint8)
    shown = clean.astype(np.int16)
    shown[fill.regions(H, W)[0]] += 4  # the band, MSE 16
    box = (-5.0, 30.0, 20.0, 60.0)  # an object half outside the frame, over the left band
    shown[30:60, 0:20] = 255 - shown[30:60, 0:20]  # ... very unlike the clean scene
    shown = shown.astype(np.uint8)
    kept = ~fill.boxes_mask([box], np.eye(3), (H, W), grow=0)
    assert not kept[30:60, 0:20].any() and kept[29, 0] and kept[60, 0] and kept[30, 21]
    assert fill.band_psnr(shown, clean, kept)[0] == pytest.approx(db(16), abs=1e-6)
    assert fill.band_psnr(shown, clean)[0] < db(16) - 10  # counted, it wrecks the band


def test_a_shaken_frame_is_registered_back_to_the_clean_one(shaky):
    """The input frames themselves, each shaken by up to a few px and a degree from the clean
    rendering: registered back to a few hundredths of a pixel, and their band shows the scene
    as well as their centre does (gap ~0)."""
    corners = np.array([[[0, 0], [W - 1, 0], [W - 1, H - 1], [0, H - 1]]], np.float64)
    for index in range(1, len(shaky)):
        shift = np.abs(shaky.poses[index, :2] - shaky.intended[index, :2]).max()
        assert shift > 1.0  # really shaken
        result = fill.frame_fill(luma(shaky.frame(index)), shaky, index)
        true = fill.input_to_clean(shaky, index)
        error = cv2.perspectiveTransform(corners, result.to_clean) - \
            cv2.perspectiveTransform(corners, true)
        assert np.abs(error).max() < 0.1
        assert result.band_db > 40 and result.centre_db > 40
        assert abs(result.gap_db) < 0.5
        assert result.uncovered == 0.0  # every output pixel shows this input frame


def test_a_wrong_registration_shows_in_the_band(shaky):
    """The same measure with the registration off by 2 px scores the frame far lower: the
    figures above are not reached by any registration."""
    index = 2
    shown = luma(shaky.frame(index))
    true = fill.input_to_clean(shaky, index)
    off = true @ np.array([[1.0, 0, 2.0], [0, 1, 0], [0, 0, 1]])
    for matrix, good in ((true, True), (off, False)):
        reference, valid = fill.clean_view(shaky, index, matrix, (H, W))
        band_db, centre_db = fill.band_psnr(shown, reference, valid)
        assert (band_db > 40) == good and (centre_db > 40) == good


def test_a_black_border_and_a_stale_fill_make_the_band_worse(shaky):
    """A stabilized frame (the input warped to the clean view) with its uncovered pixels black,
    or taken from the previous frame's picture: the band is more than 6 dB worse than the
    centre, the fill mask is where the input does not reach, and the clip's share counts it."""
    frames = []
    previous = None
    for index in range(len(shaky)):
        to_clean = fill.input_to_clean(shaky, index)
        picture = luma(shaky.frame(index))
        warped = cv2.warpAffine(picture, to_clean[:2], (W, H), flags=cv2.INTER_LINEAR,
                                borderMode=cv2.BORDER_CONSTANT, borderValue=16)
        inside = cv2.warpAffine(np.ones((H, W), np.uint8), to_clean[:2], (W, H),
                                flags=cv2.INTER_NEAREST) > 0
        uncovered = fill.uncovered_mask(np.linalg.inv(to_clean), (H, W))
        assert abs(uncovered.mean() - (1 - inside.mean())) < 0.01
        if index and previous is not None:
            stale = np.where(inside, warped, previous)  # "keep": last output, no motion
            result = fill.frame_fill(stale, shaky, index)
            assert result.gap_db < -fill.WORSE_DB
        previous = warped
        result = fill.frame_fill(warped, shaky, index)
        frames.append(result)
        if uncovered.mean() > 0.02:
            assert result.gap_db < -fill.WORSE_DB
            assert result.uncovered == pytest.approx(uncovered.mean(), abs=0.01)
            assert result.uncovered_db < 20  # black where the scene should be
        elif uncovered.mean() == 0:
            assert result.uncovered_db is None
    measure = fill.FillMeasure(frames)
    worse = [f.gap_db < -fill.WORSE_DB for f in frames]
    assert measure.worse_share == pytest.approx(np.mean(worse)) and measure.worse_share > 0
    assert measure.gap_db == pytest.approx(np.mean([f.gap_db for f in frames]))
    assert measure.worst(1)[0].band_db == min(f.band_db for f in frames)


def test_the_uncovered_mask_of_a_shift():
    to_input = np.array([[1.0, 0, 10], [0, 1, 0], [0, 0, 1]])  # output p shows input p + 10
    mask = fill.uncovered_mask(to_input, (H, W))
    assert mask[:, W - 10:].all() and not mask[:, : W - 10].any()


def test_objects_and_the_followed_subject_are_left_out_at_their_own_time():
    """Objects crossing the border and a followed subject, pasted in the input: with their
    whole boxes (not clipped to the frame) left out the frame scores as the scene; an object
    half outside the frame has a box reaching beyond it."""
    base = make_clip(W, H, 5, shake_px=2.0, shake_deg=0.5, objects=2, object_area=0.1,
                     subject_area=0.1, seed=4)
    base.objects[:2] = clips.crossing(base.objects[:2], W, H, 5)
    boxes = clips.true_boxes(base, 0)
    assert len(boxes) == 3  # two objects and the subject
    assert any(x0 < 0 or x1 > W for x0, _, x1, _ in boxes[:2])  # entering across the border
    index = 1
    result = fill.frame_fill(luma(base.frame(index)), base, index)
    assert result.band_db > 40 and result.centre_db > 40 and abs(result.gap_db) < 1
    # Left in, the objects are errors: the same frame scored with no boxes left out.
    bare = dataclasses.replace(base, objects=[])
    reference, valid = fill.clean_view(bare, index, result.to_clean, (H, W))
    band_db, centre_db = fill.band_psnr(luma(base.frame(index)), reference, valid)
    assert min(band_db, centre_db) < result.centre_db - 10


def test_a_spliced_clip_is_two_scenes_with_a_cut():
    first = make_clip(W, H, 3, seed=5)
    second = make_clip(W, H, 2, seed=6)
    both = clips.Spliced([first, second])
    assert len(both) == 5 and both.cuts == [3]
    assert clips.part_at(both, 3) == (second, 0) and clips.part_at(both, 2) == (first, 2)
    assert np.array_equal(both.frame(4), second.frame(1))
    assert np.array_equal(both.poses[3:], second.poses)
    result = fill.frame_fill(luma(both.frame(4)), both, 4)
    assert abs(result.gap_db) < 0.5 and result.centre_db > 40
    clean = both.replaced(poses=None, objects=[])
    assert np.array_equal(clean.parts[1].poses, second.intended)


def test_the_generated_clips_include_the_cases_of_issue_20():
    specs = clips.generated_specs(quick=True, need_1080p=False)
    assert any(spec.intended == "pan" and not spec.then for spec in specs)
    assert any(spec.intended == "sway" for spec in specs)
    assert any(spec.cross_border and spec.objects for spec in specs)
    assert any(spec.subject_area > 0 for spec in specs)
    cut = [spec for spec in specs if spec.then is not None]
    assert cut and cut[0].total_frames == 60  # quick: as short as the others
    spliced = clips.synthetic_clip(dataclasses.replace(cut[0], width=W, height=H))
    assert isinstance(spliced, clips.Spliced) and len(spliced) == 60


def test_the_filled_share_is_read_from_old_and_new_summaries():
    assert bench_run.mean_max(bench_run.summary_value({"border": None}, "filled")) == \
        (None, None)
    assert bench_run.mean_max(bench_run.summary_value(
        {"filled": {"mean": 0.01, "max": 0.03}}, "filled")) == (0.01, 0.03)
    new = SimpleNamespace(filled={"mean": 0.02, "max": 0.05})
    assert bench_run.mean_max(bench_run.summary_value(new, "filled")) == (0.02, 0.05)
    assert bench_run.summary_value(SimpleNamespace(), "filled") is None


def test_the_report_has_a_fill_table_beside_the_main_one():
    common = dict(clip="gen_cut", frames=60, size="640x360")
    rows = [report.Row(tool=report.TRANSCODE, band_db=47.8, centre_db=48.1, band_gap_db=-0.31,
                       band_worse=0.0, **common),
            report.Row(tool="stabflow default", fov_mean=0.86, fov_min=0.83, border_mean=0.0,
                       border_max=0.0, border_own_max=0.0, filled_mean=0.012, filled_max=0.031,
                       band_db=44.1, centre_db=45.1, band_gap_db=-0.97, band_worse=0.05,
                       uncovered_db=38.2, **common),
            report.Row(tool="vid.stab", clip="real_clip", frames=10, size="640x360")]
    text = report.fill_table(rows)
    lines = text.splitlines()
    assert lines[0] == "| " + " | ".join(report.FILL_COLUMNS) + " |"
    assert len(lines) == 4  # the real clip has no band figure
    assert "| 0.86 / 0.83 | 0.0 / 0.0 / 0.0 | 1.2 / 3.1 | 44.1 / 45.1 | -0.97 / 5 % | 38.2 |" \
        in lines[3]
    assert "| — | 47.8 / 48.1 | -0.31 / 0 % | — |" in lines[2]
    document = report.document(rows, [], command="x", seconds=1, env={}, date="2026-12-24")
    assert report.table(rows) in document and text in document
    assert report.fill_table(rows[2:]) == ""
