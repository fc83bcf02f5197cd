"""SIGTERM and SIGHUP end ``stabflow`` as Ctrl-C does: the temporary output is removed, one line
on stderr, exit 128 + the signal; the handlers are the command's only while it runs."""

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from click.testing import CliRunner

from conftest import TEST_STAGES
from media import write_clip
from stabflow.cli import main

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
