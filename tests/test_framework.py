"""The framework's contracts end to end: one analysis step, caps before the first frame, camera
paths of every transform kind, and misbehaving stages blamed by name."""

import av

import numpy as np
import pytest

import framework_stages
from media import probe
from stabflow import Chain, Pipeline, RigidTransform, Transform
from stabflow.errors import ConfigError, StabflowError



def pipeline(**stages) -> Pipeline:
    # by module name (tests/ is on sys.path), so SEEN_CAPS is this module's
    return Pipeline.from_dict({"plugins": ["framework_stages"], "stages": stages})


def test_the_runner_and_analysis_step_measure_the_same_path(clip, tmp_path):
    """One loop: the path a run reports is what the chain's analysis step gives on the decoded
    frames, its stages started for the stream as a run starts them."""
    default = pipeline()
    summary = default.run(clip, tmp_path / "out.mp4")
    chain = Chain.from_pipeline(default)
    poses = []
    with default.build("source").open(clip, video_only=True) as reader:
        chain.start(reader.streams.video)
        for frame in reader:
            poses.append(chain.step(chain.proxy(frame)).pose.vector)
    np.testing.assert_array_equal(np.array(poses), summary.path)
    assert summary.components == ("x", "y", "theta")


def test_stages_learn_the_stream_before_the_first_frame(clip, tmp_path):
    framework_stages.SEEN_CAPS.clear()
    pipeline(smoother="caps-recorder").run(clip, tmp_path / "out.mp4")
    (caps,) = framework_stages.SEEN_CAPS
    video = caps.video
    assert (video.width, video.height, video.frames) == (160, 120, 24)
    with av.open(str(clip)) as container:
        stream = container.streams.video[0]
        assert video.time_base == stream.time_base and video.fps == stream.average_rate
    assert video.pixel_aspect == 1
    assert video.fps and video.duration == pytest.approx(probe(clip)["duration"], abs=0.06)
    assert caps.transform is RigidTransform


def test_a_homography_path_flows_through_smoother_and_warp(clip, tmp_path):
    summary = pipeline(motion="homography-lsq", smoother={"name": "caps-recorder"}).run(
        clip, tmp_path / "out.mp4")
    assert summary.frames == 24 and summary.path.shape == (24, 8)
    assert summary.components == Transform.components
    # The test clip pans (1, 0.5) px per frame: a homography measures it too.
    steps = np.diff(summary.path[:, :2], axis=0)
    np.testing.assert_allclose(np.median(steps, axis=0), [1.0, 0.5], atol=0.2)
    assert len(probe(tmp_path / "out.mp4")["pts"]) == 24


def test_an_estimate_outside_its_declared_kind_fails_loudly(clip, tmp_path):
    with pytest.raises(StabflowError, match=r"motion stage 'liar' \(plugin 'framework_stages'\) "
                                            r"returned SimilarityTransform.* outside its "
                                            r"declared kind 'rigid'"):
        pipeline(motion="liar").run(clip, tmp_path / "out.mp4")
    assert list(tmp_path.iterdir()) == []


def test_a_smoother_that_cannot_smooth_the_path_is_refused(clip, tmp_path):
    with pytest.raises(ConfigError, match=r"stages.smoother: smoother stage 'kalman' \(plugin "
                                          r"'kalman'\) cannot smooth scale of the similarity path "
                                          r"that motion stage 'zoom' measures"):
        pipeline(motion="zoom")  # at validation, before any media is opened
    # a smoother of any component takes it
    summary = pipeline(motion="zoom", smoother="caps-recorder").run(clip, tmp_path / "z.mp4")
    assert summary.path.shape == (24, 4)
    assert summary.path[-1, 3] == pytest.approx(1.001 ** 23)


def test_a_smoother_releasing_nan_is_named_and_leaves_no_output(clip, tmp_path):
    with pytest.raises(StabflowError, match=r"smoother stage 'nan' \(plugin .*\): released the "
                                            r"pose \[nan, nan, nan\]; expected 3 finite values"):
        pipeline(smoother="nan").run(clip, tmp_path / "out.mp4")
    assert list(tmp_path.iterdir()) == []


def test_a_compensator_returning_a_bad_picture_is_blamed_not_the_sink(clip, tmp_path):
    with pytest.raises(StabflowError, match=r"^compensator stage 'shrink' \(plugin .*\): returned "
                                            r"a 80x60 picture .* at frame 0 for a 160x120 input"):
        pipeline(compensator="shrink").run(clip, tmp_path / "out.mp4")
    assert list(tmp_path.iterdir()) == []


def test_auto_framing_plans_over_the_whole_clip_and_reports_its_crop(clip, tmp_path):
    from stabflow import bus

    phases = []
    events = bus.Bus()
    events.subscribe(lambda m: phases.append(m.phase), bus.Progress)
    default = Pipeline.from_dict({"stages": {
        "smoother": {"name": "kalman", "model_x": "zero", "model_y": "zero",
                     "model_theta": "zero"},
        "compensator": {"name": "warp", "framing": "auto", "max_crop": 0.3}}})
    summary = default.run(clip, tmp_path / "out.mp4", bus=events)
    assert phases[0] == "analyse" and phases[-1] == "render"  # two passes: it needs every warp
    # The test clip pans 23 px in x over the run and the tripod holds frame 0: auto crops once.
    crop = summary.crop
    assert crop["min"] == crop["max"] and 0.2 < crop["max"] < 0.3
    assert summary.border["max"] < 1e-3
    assert f"crop {100 * crop['max']:.1f} %" in summary.line()
    assert len(probe(tmp_path / "out.mp4")["pts"]) == 24
