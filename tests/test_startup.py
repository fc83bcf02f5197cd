"""Start-up: what only a later step needs is imported when that step comes, so a run reaches its
first frame soon (``bench/startup.py`` measures how soon)."""

import subprocess
import sys
from pathlib import Path

STABFLOW = str(Path(sys.executable).parent / "stabflow")
PROBE = '''
import sys

import stabflow


def imported(*names):
    return [name for name in names if name in sys.modules]


@stabflow.hookimpl
def stabflow_start_pipeline(info):
    late = imported("scipy", "filterpy")
    sys.stderr.write(f"at the first frame: {late}\\n")


@stabflow.hookimpl
def stabflow_finish_pipeline(info, summary):
    sys.stderr.write(f"at the end: {imported('scipy', 'filterpy')}\\n")
'''


def test_the_default_pipeline_imports_scipy_only_once_it_smooths(clip, tmp_path):
    """No scipy (filterpy imports scipy.stats) before the first frame;
    the Kalman smoother imports filterpy, and scipy with it, at its first pose."""
    probe = tmp_path / "probe.py"
    probe.write_text(PROBE)
    result = subprocess.run([STABFLOW, "run", "-i", str(clip), "-o", str(tmp_path / "out.mp4"),
                             "-p", str(probe)], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert "at the first frame: []\n" in result.stderr
    assert "at the end: ['scipy', 'filterpy']\n" in result.stderr
