"""stabflow: a plugin-based video stabilization framework."""

import pluggy

__version__ = "0.1.0"

hookimpl = pluggy.HookimplMarker("stabflow")

from .geometry import RigidTransform, Transform  # noqa: E402
from .properties import Property  # noqa: E402
from .stage import (  # noqa: E402
    Clusterer,
    Clustering,
    Compensator,
    FeatureBackend,
    Frame,
    Matches,
    MotionEstimate,
    MotionModel,
    Picture,
    Proxy,
    Sink,
    Smoother,
    Source,
    Stage,
)

__all__ = [
    "__version__", "hookimpl", "Property", "Transform", "RigidTransform", "Stage", "Source",
    "Sink", "FeatureBackend", "Clusterer", "MotionModel", "Smoother", "Compensator", "Picture",
    "Frame", "Proxy", "Matches", "Clustering", "MotionEstimate", "Pipeline",
]


def __getattr__(name):
    if name == "Pipeline":
        from .runner import Pipeline

        return Pipeline
    raise AttributeError(name)
