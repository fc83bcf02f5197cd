"""The default chain end to end, through files, against the known shake of generated clips."""

import numpy as np
import pytest

from media import probe
from stabflow import Pipeline, bus
from stabflow.config import default_pipeline_path
from stabflow.demo import write_clip
from stabflow.synthetic import make_clip, trajectory_error

PIPELINES = default_pipeline_path().parent


@pytest.fixture(scope="module")
def shaky(tmp_path_factory):
    """320x240, 40 frames: a 1.5 px/frame pan, 4 px and 1° of shake, two moving objects."""
    clip = make_clip(320, 240, 40, shake_px=4.0, shake_deg=1.0, pan_px_per_frame=(1.5, 0.0),
                     objects=2, object_area=0.2, seed=11)
    path = tmp_path_factory.mktemp("default") / "shaky.mp4"
    write_clip(path, clip)
    return clip, path


def test_default_pipeline_recovers_the_known_shake_and_keeps_the_audio(shaky, tmp_path):
    clip, source = shaky
    summary = Pipeline.from_yaml(None).run(source, tmp_path / "stable.mp4")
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
