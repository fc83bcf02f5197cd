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
    unused = [name for name in ("scipy.stats", "scipy.ndimage") if name in sys.modules]
    sys.stderr.write(f"unused modules imported: {unused}\\n")
'''


def test_the_default_pipeline_imports_filterpy_and_scipy_beside_the_run(clip, tmp_path):
    """filterpy (slower to import than the rest of start-up) is imported on a thread of its
    own while the input opens and the first frames are analysed: the main thread never waits
    for it before the smoother needs it. scipy.stats and scipy.ndimage, which filterpy's
    package imports and its Kalman filter does not use, are not imported at all."""
    probe = tmp_path / "probe.py"
    probe.write_text(PROBE)
    result = subprocess.run([STABFLOW, "run", "-i", str(clip), "-o", str(tmp_path / "out.mp4"),
                             "-p", str(probe)], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert "imported by: [('filterpy', 'stabflow-imports'), ('scipy', 'stabflow-imports')]" \
        in result.stderr
    assert "unused modules imported: []" in result.stderr


WHOLE_AFTER = '''
import numpy as np

from stabflow_plugins.kalman.filterpy_kalman import KalmanFilter

kf = KalmanFilter(dim_x=2, dim_z=1)
kf.F, kf.H = np.array([[1.0, 1.0], [0.0, 1.0]]), np.array([[1.0, 0.0]])
kf.predict()
kf.update(np.array([1.0]))
likelihood = kf.log_likelihood  # filterpy.stats.logpdf, imported now

import filterpy

assert filterpy.discrete_bayes.normalize(np.array([1.0, 3.0]))[1] == 0.75  # from the package

import filterpy.stats
from filterpy.kalman import KalmanFilter as Again, UnscentedKalmanFilter  # noqa: F401

assert Again is KalmanFilter
assert filterpy.stats.logpdf.__module__ == "filterpy.stats.stats", filterpy.stats.logpdf
assert np.isclose(likelihood, filterpy.stats.logpdf(x=kf.y, cov=kf.S)), likelihood
print("whole")
'''


def test_filterpy_stays_whole_for_plugins_after_the_smoother_imported_its_filter():
    """The smoother imports filterpy's Kalman filter without filterpy.stats and
    filterpy.discrete_bayes; a plugin importing filterpy afterwards gets all of it, its Kalman
    filter the same class, its log-likelihood right (in a fresh interpreter: the suite has
    imported filterpy whole already)."""
    result = subprocess.run([sys.executable, "-c", WHOLE_AFTER], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "whole"
