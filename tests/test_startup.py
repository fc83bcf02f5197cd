"""Start-up: what only a later step needs is imported on a thread beside the run, so a run
reaches its first frame soon (``bench/startup.py`` measures how soon)."""

import subprocess
import sys
from pathlib import Path

STABFLOW = str(Path(sys.executable).parent / "stabflow")
PROBE = '''
import sys
import threading

import stabflow

importers = {}


class Watch:
    """Notes the thread that first imports each watched package; finds nothing itself."""

    def find_spec(self, name, path=None, target=None):
        if name in ("scipy", "filterpy") and name not in importers:
            importers[name] = threading.current_thread().name
        return None


sys.meta_path.insert(0, Watch())


@stabflow.hookimpl
def stabflow_finish_pipeline(info, summary):
    sys.stderr.write(f"imported by: {sorted(importers.items())}\\n")
'''


def test_the_default_pipeline_imports_filterpy_and_scipy_beside_the_run(clip, tmp_path):
    """filterpy (which imports scipy.stats, slower than the rest of start-up) is imported on
    a thread of its own while the input opens and the first frames are analysed: the main
    thread never waits for it before the smoother needs it."""
    probe = tmp_path / "probe.py"
    probe.write_text(PROBE)
    result = subprocess.run([STABFLOW, "run", "-i", str(clip), "-o", str(tmp_path / "out.mp4"),
                             "-p", str(probe)], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert "imported by: [('filterpy', 'stabflow-imports'), ('scipy', 'stabflow-imports')]" \
        in result.stderr
