"""The runner: streaming with bounded memory, the bus, two-pass smoothing, the Python API."""

import os
import re
import sys

import numpy as np
import pytest

from conftest import TEST_STAGES
from media import probe
from stabflow import Chain, Picture, Pipeline, Proxy, bus
from stabflow.errors import StageError, UsageError

WINDOW_PROBE = '''
import os
import threading
import numpy as np
import stabflow
from stabflow import hookimpl

in_flight = {"analysed": 0, "compensated": 0, "most": 0, "order": [], "detected": [],
             "matched": [], "nice": set()}

class CountingFeatures(stabflow.FeatureBackend):
    name = "counting"
    description = "No features; counts frames analysed."
    properties = (stabflow.Property("fail_at", int, None, "detect raises at this frame",
                                    nullable=True),)
    def detect(self, proxy):
        if proxy.index == self.props["fail_at"]:
            raise ValueError(f"no keypoints at {proxy.index}")
        in_flight["detected"].append((proxy.index, threading.current_thread().name))
        in_flight["nice"].add(os.getpriority(os.PRIO_PROCESS, threading.get_native_id()))
        return ("found", proxy.index)
    def match(self, proxy, detected):
        in_flight["matched"].append((proxy.index, detected))
        in_flight["analysed"] += 1
        in_flight["order"].append("a")
        gap = in_flight["analysed"] - in_flight["compensated"]
        in_flight["most"] = max(in_flight["most"], gap)
        return stabflow.Matches.empty()

class CountingCompensator(stabflow.Compensator):
    name = "counting"
    description = "Leaves frames as they are; counts frames compensated."
    def compensate(self, picture, warp):
        in_flight["compensated"] += 1
        in_flight["order"].append("c")
        return picture

class WholePath(stabflow.Smoother):
    name = "whole-path"
    description = "Needs the whole path: the mean pose."
    lookahead = None
    def __init__(self, **props):
        super().__init__(**props)
        self.poses = []
    def push(self, pose, reliable=True):
        self.poses.append(pose)
        return []
    def finish(self):
        return [np.mean(self.poses, axis=0)] * len(self.poses)

@hookimpl
def stabflow_register_stages(registry):
    for stage in (CountingFeatures, CountingCompensator, WholePath):
        registry.register(stage)
'''


@pytest.fixture
def window_probe(tmp_path):
    path = tmp_path / "window_probe.py"
    path.write_text(WINDOW_PROBE)
    return path


def probe_state(pipeline):
    plugin = next(p for name, p in pipeline.config.plugins.manager.list_name_plugin()
                  if name.endswith("window_probe.py"))
    return plugin.in_flight


def test_frames_in_flight_are_bounded_by_the_smoothers_lookahead(write_pipeline, window_probe,
                                                                 clip, tmp_path):
    from conftest import EXAMPLES

    path = write_pipeline(
        plugins=[str(TEST_STAGES), str(window_probe), str(EXAMPLES / "moving_average.py")],
        stages={"features": "counting", "compensator": "counting",
                "smoother": {"name": "moving-average", "radius": 4}})
    pipeline = Pipeline.from_yaml(path)
    pipeline.run(clip, tmp_path / "out.mp4")
    state = probe_state(pipeline)
    assert state["analysed"] == state["compensated"] == 24
    assert state["most"] == 4 + 1  # the lookahead plus the frame being analysed


@pytest.mark.parametrize("smoother", ["identity", "whole-path"])
def test_detect_runs_on_its_own_thread_in_frame_order_and_feeds_match(
        write_pipeline, window_probe, clip, tmp_path, smoother):
    path = write_pipeline(plugins=[str(TEST_STAGES), str(window_probe)],
                          stages={"features": "counting", "smoother": smoother})
    pipeline = Pipeline.from_yaml(path)
    niceness = os.getpriority(os.PRIO_PROCESS, 0)
    pipeline.run(clip, tmp_path / "out.mp4")
    state = probe_state(pipeline)
    assert [index for index, _ in state["detected"]] == list(range(24))
    assert {thread for _, thread in state["detected"]} == {"stabflow-detect"}
    assert state["matched"] == [(index, ("found", index)) for index in range(24)]
    if sys.platform.startswith("linux"):
        # Detection yields to the encoder running beside it (one pass); in the first of two
        # passes nothing else needs the cores. The caller never changes.
        lowered = min(niceness + 10, 19) if smoother == "identity" else niceness
        assert state["nice"] == {lowered}
        assert os.getpriority(os.PRIO_PROCESS, 0) == niceness


def test_a_failing_detect_is_reported_naming_the_stage_and_frame(write_pipeline, window_probe,
                                                                  clip, tmp_path):
    path = write_pipeline(plugins=[str(TEST_STAGES), str(window_probe)],
                          stages={"features": {"name": "counting", "fail_at": 7}})
    with pytest.raises(StageError, match=r"features stage 'counting' .* failed at frame 7: "
                                         r"ValueError: no keypoints at 7"):
        Pipeline.from_yaml(path).run(clip, tmp_path / "out.mp4")
    assert not [name for name in os.listdir(tmp_path) if "out" in name]  # nor a partial file


def test_whole_path_smoother_analyses_first_then_renders(write_pipeline, window_probe, clip,
                                                          tmp_path):
    path = write_pipeline(plugins=[str(TEST_STAGES), str(window_probe)],
                          stages={"features": "counting", "compensator": "counting",
                                  "smoother": "whole-path"})
    pipeline = Pipeline.from_yaml(path)
    summary = pipeline.run(clip, tmp_path / "out.mp4")
    assert probe_state(pipeline)["order"] == ["a"] * 24 + ["c"] * 24
    assert summary.frames == 24 and len(probe(tmp_path / "out.mp4")["pts"]) == 24


def test_bus_carries_progress_stage_data_and_end_of_stream(write_pipeline, clip, tmp_path):
    received = []
    messages = bus.Bus()
    messages.subscribe(received.append)
    Pipeline.from_yaml(write_pipeline()).run(clip, tmp_path / "out.mp4", bus=messages)
    progress = [m for m in received if isinstance(m, bus.Progress)]
    assert [m.frame for m in progress] == list(range(1, 25))
    assert all(m.total == 24 for m in progress)
    motion = [m for m in received if isinstance(m, bus.StageData) and m.source == "motion"]
    assert len(motion) == 23 and motion[0].data["status"] == "ok"
    assert isinstance(received[-1], bus.EndOfStream) and received[-1].frames == 24


def test_api_runs_with_overrides_and_returns_the_camera_path(write_pipeline, clip, tmp_path):
    pipeline = Pipeline.from_yaml(write_pipeline())
    summary = pipeline.run(clip, tmp_path / "out.mkv", **{"sink.crf": 28, "features.step": 6})
    # The test chain's motion model measures translation: the path is (x, y) per frame.
    assert summary.frames == 24 and summary.path.shape == (24, 2)
    assert summary.components == ("x", "y")
    # The test clip pans +1 px/frame in x and +0.5 in y (see media.textured_frames).
    steps = np.diff(summary.path[:, :2], axis=0)
    np.testing.assert_allclose(np.median(steps, axis=0), [1.0, 0.5], atol=0.15)
    assert probe(tmp_path / "out.mkv")["streams"][0] == ("video", "h264")


def test_stages_work_on_numpy_frames_without_a_runner(write_pipeline):
    import cv2

    from media import textured_frames

    analysis = Chain.from_pipeline(Pipeline.from_yaml(write_pipeline())).analysis
    estimates = []
    for index, bgr in enumerate(textured_frames(3, shift=(2.0, -1.0))):
        grey = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)
        picture = Picture([grey], [(1.0, 1.0)], 160, 120, [0])
        step = analysis.step(Proxy.from_picture(picture, 160, index))
        if step.estimate is not None:
            estimates.append(step.estimate.transform.translation)
    np.testing.assert_allclose(estimates, [[2.0, -1.0]] * 2, atol=0.1)


def test_proxy_is_grey_downscaled_and_maps_back_to_frame_coordinates():
    luma = np.zeros((120, 160), np.uint16)
    proxy = Proxy.from_picture(Picture([luma], [(1.0, 1.0)], 160, 120, [64], depth=10), 80, 0)
    assert proxy.image.shape == (60, 80) and proxy.image.dtype == np.uint8
    assert proxy.scale == 2.0
    # Proxy pixel centres map to full-resolution pixel centres, origin at the frame centre.
    np.testing.assert_allclose(proxy.to_frame([[0, 0], [39.5, 29.5]]), [[-79.0, -59.0], [0, 0]])


@pytest.mark.parametrize("kind, stage", [
    ("features", "lk"), ("clusterer", "everyone"), ("motion", "median-shift"),
    ("smoother", "identity"), ("compensator", "shift"),
])
def test_each_default_stage_can_be_swapped_alone_for_a_test_stage(tmp_path, clip, kind, stage):
    import yaml

    path = tmp_path / "one_swapped.yaml"
    path.write_text(yaml.safe_dump({"plugins": [str(TEST_STAGES)], "stages": {kind: stage}}))
    pipeline = Pipeline.from_yaml(path)
    names = {k: s.info.name for k, s in pipeline.config.stages.items()}
    assert names == {"source": "av", "features": "sift", "clusterer": "fuzzy", "motion": "rigid",
                     "smoother": "kalman", "compensator": "warp", "fill": "black", "sink": "av",
                     kind: stage}
    summary = pipeline.run(clip, tmp_path / "out.mp4")
    assert summary.frames == 24 and len(probe(tmp_path / "out.mp4")["pts"]) == 24
    # Whatever was swapped, the path measured still follows the clip's +1/+0.5 px pan.
    steps = np.median(np.diff(summary.path[:, :2], axis=0), axis=0)
    np.testing.assert_allclose(steps, [1.0, 0.5], atol=0.2)


def test_pipeline_from_a_mapping_and_a_failure_on_the_bus(clip, tmp_path, window_probe):
    """Scripts build pipelines from dicts; an output the sink cannot write is refused before
    any media is opened; a run failing at a frame posts an Error before raising."""
    from conftest import TEST_CHAIN

    plugins = [str(TEST_STAGES), str(window_probe)]
    pipeline = Pipeline.from_dict({"plugins": plugins, "stages": TEST_CHAIN})
    assert pipeline.run(clip, tmp_path / "a.mp4").frames == 24
    errors = []
    messages = bus.Bus()
    messages.subscribe(errors.append, bus.Error)
    refusal = (f"output '{tmp_path / 'b.xyz'}': FFmpeg has no container for extension .xyz; "
               "set stages.sink.container")
    with pytest.raises(UsageError, match=re.escape(refusal)):
        pipeline.run(clip, tmp_path / "b.xyz", bus=messages)
    assert not errors and not list(tmp_path.glob("*b.*xyz"))

    failing = Pipeline.from_dict({"plugins": plugins, "stages": {
        **TEST_CHAIN, "features": {"name": "counting", "fail_at": 3}}})
    with pytest.raises(StageError) as raised:
        failing.run(clip, tmp_path / "c.mp4", bus=messages)
    assert [e.text for e in errors] == [str(raised.value)]
    assert "failed at frame 3" in errors[0].text and not list(tmp_path.glob("*c.*mp4"))


def test_output_gets_the_mode_of_a_new_file(write_pipeline, clip, tmp_path):
    import os

    umask = os.umask(0o022)
    try:
        Pipeline.from_yaml(write_pipeline()).run(clip, tmp_path / "out.mp4")
    finally:
        os.umask(umask)
    assert (tmp_path / "out.mp4").stat().st_mode & 0o777 == 0o644


GREEDY_SMOOTHER = '''
import numpy as np
import stabflow

class Hoarder(stabflow.Smoother):
    name = "hoarder"
    description = "Says it needs no lookahead, then keeps every frame."
    def push(self, pose, reliable=True):
        return []
    def finish(self):
        return []

@stabflow.hookimpl
def stabflow_register_stages(registry):
    registry.register(Hoarder)
'''


def test_a_smoother_breaking_its_lookahead_is_stopped_and_named(write_pipeline, clip, tmp_path):
    plugin = tmp_path / "hoarder.py"
    plugin.write_text(GREEDY_SMOOTHER)
    pipeline = Pipeline.from_yaml(write_pipeline(plugins=[str(TEST_STAGES), str(plugin)],
                                                 stages={"smoother": "hoarder"}))
    with pytest.raises(StageError, match=r"smoother stage 'hoarder' \(plugin '.*hoarder.py'\): "
                                         r"holds 1 frames, more than its lookahead of 0"):
        pipeline.run(clip, tmp_path / "out.mp4")
    assert not list(tmp_path.glob("*.mp4"))


def test_two_runs_at_once_leave_the_library_thread_settings_as_they_found_them(tmp_path,
                                                                                write_pipeline,
                                                                                clip):
    """Runs hold OpenCV at one thread while any of them is going; the last one out restores
    the caller's setting, whatever order they end in."""
    import threading

    import cv2

    import stabflow

    before = cv2.getNumThreads()
    cv2.setNumThreads(3)
    try:
        pipeline = stabflow.Pipeline.from_yaml(write_pipeline())
        errors = []

        def run(name):
            try:
                pipeline.run(clip, tmp_path / f"{name}.mp4")
            except Exception as error:  # noqa: BLE001 - reported below
                errors.append(error)

        threads = [threading.Thread(target=run, args=(name,)) for name in ("a", "b")]
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join()
        assert not errors
        assert cv2.getNumThreads() == 3
    finally:
        cv2.setNumThreads(before)


def test_frames_iterates_the_stabilized_frames_and_stops_when_left(tmp_path, write_pipeline,
                                                                   clip):
    import stabflow

    pipeline = stabflow.Pipeline.from_yaml(write_pipeline())
    frames = list(pipeline.frames(clip))
    pipeline.run(clip, tmp_path / "out.mp4")
    written = probe(tmp_path / "out.mp4")
    assert [f.index for f in frames] == list(range(len(written["pts"])))
    assert [float(f.pts * f.time_base) for f in frames] == written["pts"]
    assert frames[0].picture.planes[0].shape == (120, 160)
    for index, frame in enumerate(pipeline.frames(clip)):  # leaving early stops the run
        if index == 2:
            break
    assert not list(tmp_path.glob("*.partial*"))
    with pytest.raises(stabflow.errors.MediaError, match="no such file"):
        next(pipeline.frames(tmp_path / "missing.mp4"))


def test_side_by_side_shows_the_input_beside_the_stabilized_output(tmp_path, write_pipeline,
                                                                   clip):
    from click.testing import CliRunner

    from stabflow.cli import main

    pipeline = write_pipeline()
    Pipeline.from_yaml(pipeline).run(clip, tmp_path / "alone.mp4")
    result = CliRunner().invoke(main, ["run", str(pipeline), "-i", str(clip), "-o",
                                       str(tmp_path / "both.mp4"), "--side-by-side", "-q"])
    assert result.exit_code == 0, result.output
    both, alone, original = (probe(p) for p in (tmp_path / "both.mp4", tmp_path / "alone.mp4",
                                                 clip))
    assert (both["width"], both["height"]) == (320, 120) and both["pts"] == original["pts"]
    for index in (0, len(original["frames"]) - 1):
        left = both["frames"][index][:, :160].astype(float)
        right = both["frames"][index][:, 160:].astype(float)
        # Lossy encodes of the same pictures: within a few grey levels on average.
        assert np.abs(left - original["frames"][index]).mean() < 3
        assert np.abs(right - alone["frames"][index]).mean() < 3


@pytest.mark.parametrize("memory", [64.0, 0.01])  # one pass; two (the lookahead holds no frame)
def test_detection_on_several_threads_gives_the_motion_one_thread_gives(clip, tmp_path,
                                                                         monkeypatch, memory):
    """analysis.threads frames are detected at once, each on a thread of the pool, in order;
    matching, trust and the fit stay on one thread, so the camera path is bit for bit the
    one-thread path."""
    import threading

    from stabflow_plugins.sift import SiftFeatures

    detect, threads_seen = SiftFeatures.detect, set()

    def recorded(self, proxy):
        threads_seen.add(threading.current_thread().name)
        return detect(self, proxy)

    monkeypatch.setattr(SiftFeatures, "detect", recorded)
    paths = {}
    for threads in (1, 2, 3):
        threads_seen.clear()
        pipeline = Pipeline.from_yaml(None, overrides=[f"analysis.threads={threads}",
                                                       f"analysis.memory={memory}"])
        summary = pipeline.run(clip, tmp_path / f"out{threads}_{memory}.mp4")
        assert summary.frames == 24 and (summary.latency is None) == (memory < 1)
        assert len(threads_seen) == threads, threads_seen
        paths[threads] = summary.path
    assert np.abs(paths[1]).max() > 0.5  # the clip shakes
    for threads in (2, 3):
        np.testing.assert_array_equal(paths[threads], paths[1])
    digests = {Pipeline.from_yaml(None, overrides=[f"analysis.threads={threads}"]).config
               .settings_digest() for threads in (0, 1, 2)}
    assert len(digests) == 1  # a batch resumed with other threads redoes nothing
