"""filterpy's linear Kalman filter, imported without the rest of filterpy: ``KalmanFilter`` and
``Q_discrete_white_noise``, what the ``kalman`` smoother uses.

``import filterpy.kalman`` runs filterpy's package ``__init__``, which imports every module of
filterpy; its ``stats`` module imports scipy.stats, some 0.6 of filterpy's 1.0 CPU-s of import
(``python -X importtime``), slower than the rest of a run's start-up together. The linear
filter needs scipy.stats only for ``log_likelihood``, through ``filterpy.stats.logpdf``. So
while this module imports filterpy, ``filterpy.stats`` is a stand-in whose ``logpdf`` imports
the real module at its first call. The stand-in is gone once the import is done: a later
``import filterpy.stats`` (a plugin's, or a user's script) gets the real module, and every other
module of filterpy is its own.
"""

from __future__ import annotations

import importlib
import sys
import types

STATS = "filterpy.stats"


def _logpdf(*args, **kwargs):
    """filterpy.stats.logpdf, imported at its first call."""
    return importlib.import_module(STATS).logpdf(*args, **kwargs)


def _import():
    if STATS in sys.modules:  # filterpy is imported already, whole
        from filterpy.common import Q_discrete_white_noise
        from filterpy.kalman import KalmanFilter
        return KalmanFilter, Q_discrete_white_noise
    stand_in = types.ModuleType(STATS, "filterpy.stats until its first use")
    stand_in.logpdf = _logpdf
    sys.modules[STATS] = stand_in
    try:
        from filterpy.common import Q_discrete_white_noise
        from filterpy.kalman import KalmanFilter
    finally:
        if sys.modules.get(STATS) is stand_in:
            del sys.modules[STATS]
        parent = sys.modules.get("filterpy")
        if parent is not None and getattr(parent, "stats", None) is stand_in:
            del parent.stats  # set again, to the real module, by its import
    return KalmanFilter, Q_discrete_white_noise


KalmanFilter, Q_discrete_white_noise = _import()
