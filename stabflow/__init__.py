"""stabflow: a plugin-based video stabilization framework."""

import pluggy

__version__ = "0.1.0"

hookimpl = pluggy.HookimplMarker("stabflow")

from .geometry import (  # noqa: E402
    AffineTransform,
    RigidTransform,
    SimilarityTransform,
    Transform,
    TranslationTransform,
)
from .locations import Location  # noqa: E402
from .media import (  # noqa: E402
    Colour,
    Frame,
    InputStreams,
    PassthroughStream,
    Picture,
    Proxy,
    VideoStream,
)
from .properties import Property  # noqa: E402
from .stage import (  # noqa: E402
    Around,
    Caps,
    Clusterer,
    Clustering,
    Compensator,
    FeatureBackend,
    Fill,
    Matches,
    MotionEstimate,
    MotionModel,
    Neighbour,
    Sink,
    Smoother,
    Source,
    Stage,
)

__all__ = [
    "__version__", "hookimpl", "Property", "Transform", "TranslationTransform", "RigidTransform",
    "SimilarityTransform", "AffineTransform", "Stage", "Source", "Sink", "FeatureBackend",
    "Clusterer", "MotionModel", "Smoother", "Compensator", "Fill", "Around", "Neighbour",
    "Picture", "Frame", "Proxy", "Matches",
    "Clustering", "MotionEstimate", "Caps", "VideoStream", "Colour", "InputStreams",
    "PassthroughStream", "Location", "Analysis", "AnalysisStep", "Exclusion", "PathSmoother",
    "CropWindow",
    "Pipeline", "Chain", "batch",
]


def __getattr__(name):
    if name == "batch":
        from .batching import batch

        return batch
    if name == "Pipeline":
        from .engine.pipeline import Pipeline

        return Pipeline
    if name == "Chain":
        from .engine.chain import Chain

        return Chain
    if name in ("Analysis", "AnalysisStep"):
        from .engine import analysis

        return getattr(analysis, name)
    if name == "Exclusion":
        from .regions import Exclusion

        return Exclusion
    if name in ("PathSmoother", "CropWindow"):
        from . import smoothing

        return getattr(smoothing, name)
    raise AttributeError(name)
