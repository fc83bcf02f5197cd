"""Bad input through the ``stabflow`` command: each failure is one line naming the culprit, a
non-zero exit, no traceback unless --debug, and nothing lost (input untouched, no output left)."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import av
import pytest
import yaml

from conftest import TEST_CHAIN, TEST_STAGES
from media import probe, write_clip
from stabflow import Pipeline
from stabflow.errors import MediaError

STABFLOW = str(Path(sys.executable).parent / "stabflow")

EXPLODING_STAGE = '''
import stabflow

class Explode(stabflow.Compensator):
    name = "explode"
    description = "Raises at frame 5."

    def compensate(self, picture, warp):
        self.frames = getattr(self, "frames", 0) + 1
        if self.frames == 6:
            raise RuntimeError("boom at frame 5")
        return picture

@stabflow.hookimpl
def stabflow_register_stages(registry):
    registry.register(Explode)
'''

SLOW_STAGE = '''
import time
import stabflow

class Slow(stabflow.Compensator):
    name = "slow"
    description = "Sleeps a little on every frame."

    def compensate(self, picture, warp):
        time.sleep(0.05)
        return picture

@stabflow.hookimpl
def stabflow_register_stages(registry):
    registry.register(Slow)
'''


def pipeline_file(directory: Path, compensator: str = "shift", plugin: Path | None = None) -> Path:
    plugins = [str(TEST_STAGES), "stabflow_plugins.av"] + ([str(plugin)] if plugin else [])
    path = directory / "pipeline.yaml"
    path.write_text(yaml.safe_dump({"plugins": plugins,
                                    "stages": {**TEST_CHAIN, "compensator": compensator}}))
    return path


def cli_env() -> dict:
    return {**os.environ, "STABFLOW_DISABLE_PLUGIN_AUTOLOAD": "1"}


def stabflow_run(pipeline: Path, source: Path, target: Path, *flags: str):
    return subprocess.run([STABFLOW, "run", str(pipeline), "-i", str(source), "-o", str(target),
                           "-q", *flags], capture_output=True, text=True, env=cli_env(),
                          timeout=60)


def error_lines(stderr: str) -> list[str]:
    """stderr without FFmpeg's own log lines (``[libx264 @ 0x...] ...``)."""
    return [line for line in stderr.splitlines() if line and not line.startswith("[")]


def assert_one_line_error(result, *culprits: str) -> None:
    lines = error_lines(result.stderr)
    assert result.returncode != 0
    assert len(lines) == 1 and lines[0].startswith("stabflow: error: "), result.stderr
    assert "Traceback" not in result.stderr
    for culprit in culprits:
        assert culprit in lines[0]


def nothing_written(directory: Path, target: Path) -> bool:
    return not target.exists() and not [p for p in directory.rglob("*") if ".partial" in p.name]


@pytest.fixture
def work(tmp_path):
    (tmp_path / "out").mkdir()
    return tmp_path


def make_missing(path: Path) -> Path:
    return path / "missing.mp4"


def make_directory(path: Path) -> Path:
    (path / "folder.mp4").mkdir()
    return path / "folder.mp4"


def make_empty(path: Path) -> Path:
    (path / "empty.mp4").write_bytes(b"")
    return path / "empty.mp4"


def make_text(path: Path) -> Path:
    (path / "notes.mp4").write_text("this is not a video\n" * 20)
    return path / "notes.mp4"


def make_audio_only(path: Path) -> Path:
    target = path / "song.m4a"
    with av.open(str(target), "w") as container:
        stream = container.add_stream("aac", rate=8000)
        stream.layout = "mono"
        for frame_index in range(8):
            frame = av.AudioFrame(format="fltp", layout="mono", samples=1024)
            frame.sample_rate, frame.pts = 8000, frame_index * 1024
            for plane in frame.planes:
                plane.update(bytes(plane.buffer_size))
            for packet in stream.encode(frame):
                container.mux(packet)
        for packet in stream.encode(None):
            container.mux(packet)
    return target


@pytest.mark.parametrize("make, message", [
    (make_missing, "no such file"),
    (make_directory, "is a directory"),
    (make_empty, "is empty"),
    (make_text, "not a media file FFmpeg can read"),
    (make_audio_only, "has no video stream (found: audio)"),
])
def test_unreadable_input_is_one_line_naming_the_file(work, make, message):
    source = make(work)
    before = source.read_bytes() if source.is_file() else None
    target = work / "out" / "result.mp4"
    result = stabflow_run(pipeline_file(work), source, target)
    assert_one_line_error(result, str(source), message)
    assert nothing_written(work, target)
    if before is not None:
        assert source.read_bytes() == before


def test_debug_shows_the_traceback(work):
    result = stabflow_run(pipeline_file(work), work / "missing.mp4", work / "out" / "x.mp4",
                          "--debug")
    assert result.returncode != 0
    assert "Traceback" in result.stderr and "missing.mp4: no such file" in result.stderr


def test_a_truncated_file_keeps_what_decodes_and_warns(work):
    full = work / "full.mkv"
    write_clip(full, n_frames=30)
    source = work / "cut.mkv"
    source.write_bytes(full.read_bytes()[: full.stat().st_size * 6 // 10])
    before = source.read_bytes()
    target = work / "out" / "result.mp4"
    result = subprocess.run([STABFLOW, "run", str(pipeline_file(work)), "-i", str(source), "-o",
                             str(target)], capture_output=True, text=True, env=cli_env(),
                            timeout=60)
    assert result.returncode == 0, result.stderr
    assert any(line.startswith("warning: ") and str(source) in line and "truncated" in line
               for line in error_lines(result.stderr))
    decodable = probe(source)["pts"]
    assert 0 < len(decodable) < 30
    assert probe(target)["pts"] == pytest.approx(decodable, abs=1e-3)
    assert source.read_bytes() == before and nothing_written(work, work / "none")


def test_a_one_frame_video_works(work):
    source = work / "single.mp4"
    write_clip(source, n_frames=1)
    result = stabflow_run(pipeline_file(work), source, work / "out" / "result.mp4")
    assert result.returncode == 0, result.stderr
    assert len(probe(work / "out" / "result.mp4")["pts"]) == 1


def test_output_equal_to_the_input_is_refused(work):
    source = work / "clip.mp4"
    write_clip(source)
    before = source.read_bytes()
    result = stabflow_run(pipeline_file(work), source, work / "." / "clip.mp4", "--overwrite")
    assert_one_line_error(result, "output is the input")
    assert source.read_bytes() == before


def test_an_output_named_without_a_container_is_refused_before_the_run(work):
    """``-o noext`` is a usage error naming the output and the key to set, before anything is
    decoded or written."""
    source, target = work / "clip.mp4", work / "noext"
    write_clip(source)
    result = stabflow_run(pipeline_file(work), source, target)
    assert_one_line_error(result, str(target), "stages.sink.container")
    assert result.returncode == 2 and "analys" not in result.stderr
    assert nothing_written(work, target)


def test_existing_output_is_refused_without_overwrite_and_replaced_with_it(work):
    source, target = work / "clip.mp4", work / "out" / "result.mp4"
    write_clip(source)
    target.write_bytes(b"precious")
    result = stabflow_run(pipeline_file(work), source, target)
    assert_one_line_error(result, str(target), "already exists", "--overwrite")
    assert result.returncode == 2  # a usage error, as for a refused option
    assert target.read_bytes() == b"precious"

    replaced = stabflow_run(pipeline_file(work), source, target, "--overwrite")
    assert replaced.returncode == 0, replaced.stderr
    assert len(probe(target)["pts"]) == 24 and nothing_written(work, work / "none")


def test_a_target_that_cannot_be_replaced_is_one_line_and_nothing_changes(work, monkeypatch):
    """As with an immutable file (chattr +i) or a directory's sticky bit: the rename fails."""
    source, target = work / "clip.mp4", work / "out" / "result.mp4"
    write_clip(source)
    target.write_bytes(b"precious")

    def refuse(old, new):
        raise PermissionError(1, "Operation not permitted", str(new))

    monkeypatch.setattr(os, "replace", refuse)
    with pytest.raises(MediaError) as caught:
        Pipeline.from_yaml(pipeline_file(work)).run(source, target, overwrite=True)
    assert str(caught.value) == (f"{target}: cannot be written or replaced (Operation not "
                                 "permitted); nothing was changed")
    assert target.read_bytes() == b"precious" and nothing_written(work, work / "none")


def test_missing_output_directory_is_named(work):
    source = work / "clip.mp4"
    write_clip(source)
    result = stabflow_run(pipeline_file(work), source, work / "nowhere" / "result.mp4")
    assert_one_line_error(result, str(work / "nowhere"), "output directory does not exist")
    assert not (work / "nowhere").exists()


def test_a_stage_raising_mid_run_names_stage_and_plugin_and_leaves_no_output(work):
    plugin = work / "exploding.py"
    plugin.write_text(EXPLODING_STAGE)
    source, target = work / "clip.mp4", work / "out" / "result.mp4"
    write_clip(source)
    before = source.read_bytes()
    result = stabflow_run(pipeline_file(work, "explode", plugin), source, target)
    assert_one_line_error(result, "compensator stage 'explode'", str(plugin), "frame 5",
                          "boom at frame 5")
    assert nothing_written(work, target) and source.read_bytes() == before


def test_ctrl_c_exits_130_and_leaves_no_output(work):
    plugin = work / "slow.py"
    plugin.write_text(SLOW_STAGE)
    source, target = work / "long.mp4", work / "out" / "result.mp4"
    write_clip(source, n_frames=200, audio=None)
    # Ctrl-C as a terminal sends it, even when the tests themselves run in the background
    # (where the shell makes SIGINT ignored, and children inherit that).
    process = subprocess.Popen([STABFLOW, "run", str(pipeline_file(work, "slow", plugin)), "-i",
                                str(source), "-o", str(target)], stderr=subprocess.PIPE,
                               text=True, env=cli_env(),
                               preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.monotonic() + 20
    while not list((work / "out").glob("*.partial*")) and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(0.3)  # well inside the run: frames are being encoded
    process.send_signal(signal.SIGINT)
    _, stderr = process.communicate(timeout=30)
    assert process.returncode == 130, stderr
    assert "interrupted" in stderr and "Traceback" not in stderr
    assert nothing_written(work, target)
