"""SIGTERM and SIGHUP end ``stabflow`` as Ctrl-C does: the run stops at its next frame, the
temporary output is removed, one line on stderr, exit 128 + the signal; a second signal stops it
at once; the handlers are the command's only while it runs. A run's ``stop`` event, which the
signals set, is the Python API's way to the same end."""

import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from click.testing import CliRunner

from conftest import TEST_STAGES
from media import write_clip
from stabflow import batching, bus
from stabflow.cli import main
from stabflow.errors import Stopped
from stabflow import Pipeline

STABFLOW = str(Path(sys.executable).parent / "stabflow")

SELF_TERMINATING_STAGE = '''
import os
import signal
import stabflow


class Hangup(stabflow.Compensator):
    name = "hangup"
    description = "Sends its own process a SIGHUP when constructed."

    def __init__(self, **props):
        super().__init__(**props)
        os.kill(os.getpid(), signal.SIGHUP)

    def compensate(self, picture, warp):
        return picture


@stabflow.hookimpl
def stabflow_register_stages(registry):
    registry.register(Hangup)
'''


SWALLOWING_STAGE = '''
import os
import signal
import time
from pathlib import Path

import stabflow


class Swallow(stabflow.Compensator):
    name = "swallow"
    description = "At frame 5, sends its own process a SIGHUP and swallows what that raises."

    def compensate(self, picture, warp):
        self.frame = getattr(self, "frame", -1) + 1
        if self.frame == 5:
            try:  # as library code that calls back into Python may (numpy's np.unique)
                os.kill(os.getpid(), signal.SIGHUP)
                time.sleep(0.05)
            except BaseException:
                pass
        return picture


class Stuck(stabflow.Compensator):
    name = "stuck"
    description = ("At frame 5, sends its own process a SIGHUP, then another, and does not "
                   "return for 20 s unless interrupted (it then leaves a file saying so).")

    def compensate(self, picture, warp):
        self.frame = getattr(self, "frame", -1) + 1
        if self.frame == 5:
            os.kill(os.getpid(), signal.SIGHUP)
            time.sleep(0.2)  # the first signal only asks the run to stop at the next frame
            os.kill(os.getpid(), signal.SIGHUP)
            deadline = time.monotonic() + 20
            while time.monotonic() < deadline:
                time.sleep(0.01)
            Path(__file__).with_name("not-interrupted").touch()
        return picture


@stabflow.hookimpl
def stabflow_register_stages(registry):
    registry.register(Swallow)
    registry.register(Stuck)
'''


@pytest.fixture(scope="session")
def long_clip(tmp_path_factory) -> Path:
    """Long enough (400 frames) for the default pipeline to be still running when signalled."""
    path = tmp_path_factory.mktemp("long") / "clip.mp4"
    write_clip(path, n_frames=400, width=160, height=120)
    return path


@pytest.mark.parametrize("signum, code", [(signal.SIGTERM, 143), (signal.SIGHUP, 129)])
def test_a_terminating_signal_removes_the_partial_output(tmp_path, long_clip, signum, code):
    source = tmp_path / "clip.mp4"
    shutil.copy(long_clip, source)
    process = subprocess.Popen([STABFLOW, "run", "-i", str(source), "-o",
                                str(tmp_path / "stable.mp4")], stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while not list(tmp_path.glob(".stable.*.partial.mp4")) and time.monotonic() < deadline:
        assert process.poll() is None, process.communicate()[1]
        time.sleep(0.05)
    time.sleep(0.3)  # well inside the run
    process.send_signal(signum)
    _, stderr = process.communicate(timeout=60)
    lines = [line for line in stderr.splitlines() if not line.startswith("[")]  # FFmpeg's logs
    assert process.returncode == code, stderr
    assert lines == [f"stabflow: terminated ({signal.Signals(signum).name}); no output written"]
    assert os.listdir(tmp_path) == ["clip.mp4"]


@pytest.fixture
def hangup_ignored():
    """SIGHUP swallowed around the test, so that a CLI failing to handle it fails the test
    instead of killing pytest; yields the handler the CLI must restore."""
    def ignore(signum, frame):
        pass

    previous = signal.signal(signal.SIGHUP, ignore)
    yield ignore
    signal.signal(signal.SIGHUP, previous)


def test_a_signal_during_validation_ends_it_the_same_way(write_pipeline, tmp_path,
                                                         hangup_ignored):
    plugin = tmp_path / "hangup.py"
    plugin.write_text(SELF_TERMINATING_STAGE)
    path = write_pipeline(plugins=[str(TEST_STAGES), str(plugin)],
                          stages={"compensator": "hangup"})
    sigterm = signal.getsignal(signal.SIGTERM)
    result = CliRunner().invoke(main, ["validate", str(path)], catch_exceptions=False)
    assert result.exit_code == 129 and result.stdout == ""
    assert result.stderr.splitlines()[-1] == "stabflow: terminated (SIGHUP); no output written"
    assert signal.getsignal(signal.SIGHUP) is hangup_ignored
    assert signal.getsignal(signal.SIGTERM) is sigterm


@pytest.mark.parametrize("stage", ["swallow", "stuck"])
def test_a_signal_stops_the_run_whatever_the_stage_does_with_it(write_pipeline, tmp_path, clip,
                                                                hangup_ignored, stage):
    """swallow: the stage swallows anything raised while the signal arrives, and the run still
    stops at the next frame; stuck: the stage never returns, and the second signal stops it."""
    plugin = tmp_path / "signalling.py"
    plugin.write_text(SWALLOWING_STAGE)
    path = write_pipeline(plugins=[str(TEST_STAGES), str(plugin)], stages={"compensator": stage})
    out = tmp_path / "out"
    out.mkdir()
    result = CliRunner().invoke(main, ["run", str(path), "-i", str(clip), "-o",
                                       str(out / "stable.mp4")], catch_exceptions=False)
    assert result.exit_code == 129, result.output
    assert result.stderr.splitlines()[-1] == "stabflow: terminated (SIGHUP); no output written"
    assert os.listdir(out) == []
    assert not (tmp_path / "not-interrupted").exists()
    assert signal.getsignal(signal.SIGHUP) is hangup_ignored


def test_setting_stop_ends_a_run_at_the_next_frame_with_nothing_written(write_pipeline, tmp_path,
                                                                        clip):
    pipeline = Pipeline.from_yaml(write_pipeline())
    stop, steps = threading.Event(), []

    def count(message: bus.Progress) -> None:
        steps.append((message.phase, message.frame))
        if len(steps) == 5:
            stop.set()

    messages = bus.Bus()
    messages.subscribe(count, bus.Progress)
    with pytest.raises(Stopped):
        pipeline.run(clip, tmp_path / "stable.mp4", bus=messages, stop=stop)
    assert len(steps) == 5  # the sixth frame did not get through
    assert os.listdir(tmp_path) == ["pipeline.yaml"]
    with pytest.raises(Stopped):
        pipeline.analyze(clip, tmp_path / "motion.json", stop=stop)
    assert os.listdir(tmp_path) == ["pipeline.yaml"]


def test_a_stopped_batch_reports_its_files_interrupted(write_pipeline, tmp_path, clip):
    stop = threading.Event()
    stop.set()
    with pytest.raises(Stopped):
        batching.batch([clip], tmp_path / "out", write_pipeline(), jobs=1, stop=stop)
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == [batching.REPORT_NAME]
    report = json.loads((tmp_path / "out" / batching.REPORT_NAME).read_text())
    assert [f["status"] for f in report["files"]] == ["interrupted"]
