"""filterpy's linear Kalman filter, imported without the rest of filterpy: ``KalmanFilter`` and
``Q_discrete_white_noise``, what the ``kalman`` smoother uses.

``import filterpy.kalman`` runs filterpy's package ``__init__``, which imports every module of
filterpy: its ``stats`` imports scipy.stats and its ``discrete_bayes`` scipy.ndimage, some 0.7
of filterpy's 1.0 CPU-s of import (``python -X importtime``), slower than the rest of a run's
start-up together. The linear filter uses neither (``stats`` only in ``log_likelihood``). So
while this module imports filterpy, those two are stand-ins that import the real module at
their first use; ``stats``'s gives ``logpdf``, which the Kalman filters import from it. The
stand-ins leave ``sys.modules`` once the import is done: a later ``import filterpy.stats`` (a
plugin's, or a user's script) gets the real module, and ``filterpy.stats.logpdf`` or
``filterpy.discrete_bayes.predict`` reached from the package import it then.
"""

from __future__ import annotations

import importlib
import sys
import types

#: filterpy's modules the linear Kalman filter does not use, and the names its other modules
#: take from each as they are imported.
UNUSED = {"filterpy.stats": ("logpdf",), "filterpy.discrete_bayes": ()}


def _real(name: str):
    """The module ``name`` itself, imported now if it is not yet (the stand-in out of the way)."""
    module = sys.modules.get(name)
    if isinstance(module, StandIn):
        raise ImportError(f"{name} is used while filterpy's Kalman filter is being imported")
    return importlib.import_module(name)


class StandIn(types.ModuleType):
    """A module of filterpy that imports the real one at its first use."""

    def __getattr__(self, attribute: str):
        if attribute.startswith("__"):  # what the import system looks for on a module
            raise AttributeError(attribute)
        return getattr(_real(self.__name__), attribute)


def _forward(name: str, attribute: str):
    def forwarded(*args, **kwargs):
        return getattr(_real(name), attribute)(*args, **kwargs)
    forwarded.__name__ = forwarded.__qualname__ = attribute
    forwarded.__doc__ = f"{name}.{attribute}, imported at its first call."
    return forwarded


def _import():
    if "filterpy" in sys.modules:  # imported already, whole
        from filterpy.common import Q_discrete_white_noise
        from filterpy.kalman import KalmanFilter
        return KalmanFilter, Q_discrete_white_noise
    stand_ins = {}
    for name, attributes in UNUSED.items():
        stand_in = stand_ins[name] = StandIn(name, f"{name}, imported at its first use")
        for attribute in attributes:
            setattr(stand_in, attribute, _forward(name, attribute))
        sys.modules[name] = stand_in
    try:
        from filterpy.common import Q_discrete_white_noise
        from filterpy.kalman import KalmanFilter
    finally:
        for name, stand_in in stand_ins.items():
            if sys.modules.get(name) is stand_in:
                del sys.modules[name]
    return KalmanFilter, Q_discrete_white_noise


KalmanFilter, Q_discrete_white_noise = _import()
