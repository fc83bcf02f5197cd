"""The default chain end to end, through files, against the known shake of generated clips."""


import numpy as np
import pytest

from media import probe
from stabflow import Pipeline, bus
from stabflow.config import preset_path
from stabflow.demo import write_clip
from stabflow.synthetic import make_clip, trajectory_error

PIPELINES = preset_path().parent


@pytest.fixture(scope="module")
def shaky(tmp_path_factory):
    """320x240, 40 frames: a 1.5 px/frame pan, 4 px and 1° of shake, two moving objects."""
    clip = make_clip(320, 240, 40, shake_px=4.0, shake_deg=1.0, pan_px_per_frame=(1.5, 0.0),
                     objects=2, object_area=0.2, seed=11)
    path = tmp_path_factory.mktemp("default") / "shaky.mp4"
    write_clip(path, clip)
    return clip, path


@pytest.mark.parametrize("preset", [None, PIPELINES / "fast.yaml"], ids=["default", "fast"])
def test_default_and_fast_recover_the_known_shake_and_keep_the_audio(shaky, tmp_path, preset):
    clip, source = shaky
    summary = Pipeline.from_yaml(preset).run(source, tmp_path / "stable.mp4")
    px, deg = trajectory_error(summary.path, clip.poses)
    assert px < 0.5 and deg < 0.1  # camera path RMS over the clip, full-resolution pixels
    steps = np.diff(summary.path, axis=0) - np.diff(clip.poses, axis=0)
    assert np.sqrt((steps[:, :2] ** 2).sum(1).mean()) < 0.2  # per-frame motion, px RMS
    out, original = probe(tmp_path / "stable.mp4"), probe(source)
    assert out["pts"] == original["pts"] and out["audio_samples"] == original["audio_samples"]
    # The pan is kept (the desired path follows it) while the shake is removed.
    desired_steps = np.diff(summary.desired[:, 0])
    assert abs(np.median(desired_steps) - 1.5) < 0.2
    assert np.std(np.diff(summary.desired[:, :2], axis=0)) < 0.5 * np.std(
        np.diff(clip.poses[:, :2], axis=0))


def test_tripod_pipeline_holds_a_shaken_still_scene_still(tmp_path):
    clip = make_clip(320, 240, 30, shake_px=4.0, shake_deg=1.0, seed=12)
    source = tmp_path / "still.mp4"
    write_clip(source, clip)
    Pipeline.from_yaml(PIPELINES / "tripod.yaml").run(source, tmp_path / "held.mp4")
    frames = np.array(probe(tmp_path / "held.mp4")["frames"], dtype=float)
    inputs = np.array(probe(source)["frames"], dtype=float)
    centre = (slice(None), slice(40, 200), slice(50, 270))
    moved_in = np.abs(np.diff(inputs[centre], axis=0)).mean()
    moved_out = np.abs(np.diff(frames[centre], axis=0)).mean()
    assert moved_out < 0.2 * moved_in  # grey levels changing frame to frame, mean abs


def test_same_input_and_seed_give_the_same_result(shaky, tmp_path):
    _, source = shaky
    first = Pipeline.from_yaml(None).run(source, tmp_path / "a.mp4")
    second = Pipeline.from_yaml(None).run(source, tmp_path / "b.mp4")
    np.testing.assert_array_equal(first.path, second.path)
    np.testing.assert_array_equal(first.desired, second.desired)


def test_dark_frames_are_flagged_and_do_not_jerk_the_picture(tmp_path):
    clip = make_clip(320, 240, 30, shake_px=3.0, shake_deg=0.5, seed=13)
    source = tmp_path / "dark.mp4"
    original = clip.frame
    clip.frame = lambda index: original(index) * 0 if 12 <= index < 15 else original(index)
    write_clip(source, clip)
    warnings = []
    messages = bus.Bus()
    messages.subscribe(warnings.append, bus.Warning)
    summary = Pipeline.from_yaml(None).run(source, tmp_path / "out.mp4", bus=messages)
    assert summary.frames == 30 and summary.weak_frames >= 3
    assert any("frame 12: weak estimate" in w.text for w in warnings)
    # Through the dark frames the measured path holds still (identity motion, no jump) ...
    np.testing.assert_allclose(summary.path[12:15], summary.path[11:14])
    # ... and the correction applied to the frames around them moves smoothly.
    correction = summary.path - summary.desired
    assert np.abs(np.diff(correction[:, :2], axis=0)).max() < 15


PRESETS = sorted(PIPELINES.glob("*.yaml"))


@pytest.mark.parametrize("preset", PRESETS, ids=lambda p: p.stem)
def test_every_preset_says_when_to_use_it_and_runs(preset, clip, tmp_path):
    assert preset.read_text().startswith("# "), "a preset starts with a comment saying when"
    pipeline = Pipeline.from_yaml(preset)
    stages = {kind: stage.info.name for kind, stage in pipeline.config.stages.items()}
    analysis = ("klt", "ransac", "rigid") if preset.stem in ("fast", "live") else \
        ("sift", "fuzzy", "rigid")
    assert (stages["features"], stages["clusterer"], stages["motion"]) == analysis
    summary = pipeline.run(clip, tmp_path / "out.mp4")
    assert summary.frames == 24
    if preset.stem == "tripod":  # the test clip pans 23 px: more than its crop budget
        assert any("need more than max_crop 0.2" in text for text in summary.warnings)
    elif preset.stem in ("full", "fast"):  # what the zoom leaves uncovered is filled
        assert summary.crop["max"] == 0.0 if preset.stem == "full" else \
            summary.crop["max"] <= 0.03 + 1e-6  # (this clip hardly needs it: tests/test_fills.py)
        assert (summary.filled or {"max": 0.0})["max"] <= summary.border["max"]
    elif not preset.stem.startswith("paper"):  # the paper keeps black borders
        assert summary.border["max"] == 0.0, "the output shows no border on any frame"
        assert summary.crop is not None


def test_the_default_is_the_papers_chain_and_border_free():
    stages = Pipeline.from_yaml(None).config.stages
    assert [stages[k].info.name for k in ("features", "clusterer", "motion", "smoother",
                                          "compensator")] == ["sift", "fuzzy", "rigid", "kalman",
                                                              "warp"]
    assert stages["smoother"].props["max_crop"] is not None
    assert stages["compensator"].props["framing"] == "adaptive"


def test_fast_runs_in_one_pass_keeping_the_picture_its_zoom_looking_ahead(shaky, tmp_path):
    clip, source = shaky
    fast = Pipeline.from_yaml(PIPELINES / "fast.yaml")
    batched = fast.run(source, tmp_path / "a.mp4")
    # The RTS window and its batch (kalman's doc), then the frames the zoom takes to rise to
    # its 3 % at 5 % a second (30 fps: log(1 / 0.97) / -log(1 - 0.05 / 30) = 18.3).
    assert batched.latency == 48 + 48 // 4 - 1 + 19
    assert "latency 78 frames" in batched.line()
    assert 0.0 < batched.crop["mean"] <= batched.crop["max"] <= 0.03 + 1e-6  # the least needed
    # What the corrections uncover beyond the zoom shows the previous output, every such pixel.
    assert 0.0 < batched.filled["max"] and batched.border["max"] < 0.1
    live = fast.run(source, tmp_path / "b.mp4", **{"stages.smoother.mode": "causal",
                                                  "stages.smoother.window": None})
    assert live.latency == 19 and live.frames == len(clip)  # the zoom's lookahead alone
    assert trajectory_error(live.path, clip.poses)[0] < 0.5
    default = Pipeline.from_yaml(None).run(source, tmp_path / "c.mp4")
    assert default.latency is None and "two passes" in default.line()
    # The default's zoom hides all the corrections uncover (no border), fast's only 3 %.
    assert default.border["max"] == 0.0 and default.crop["mean"] > 2 * batched.crop["mean"]
