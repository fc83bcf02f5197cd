"""The per-frame analysis step: one frame in, the camera pose out.

:class:`Analysis` owns what the paper's chain does between two frames: the feature backend's
match, the motion model's estimate with the clusterer, trust reward, the reset at a scene cut,
and the accumulated camera path. The runner, the tests, the docs and the benchmark all call
:meth:`Analysis.step`, so there is one loop and one truth.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any


from .. import bus as messages
from ..errors import StageError
from ..geometry import Transform
from ..regions import Exclusion
from ..media import Proxy
from ..stage import Clusterer, FeatureBackend, Matches, MotionEstimate, MotionModel, call_stage

DETECT_NOW = object()  # step()'s default: it was given no detection, so it detects on the spot


@dataclass
class AnalysisStep:
    """What :meth:`Analysis.step` measured on one frame."""

    index: int
    matches: Matches
    estimate: MotionEstimate | None  # None on the first frame: nothing to move from
    pose: Transform  # the accumulated camera path at this frame (frame 0 -> this frame)

    @property
    def reliable(self) -> bool:
        """Whether the smoother may trust the pose (the first frame's identity is exact)."""
        return self.estimate is None or self.estimate.reliable


class Analysis:
    """The sequential part of motion measurement, one frame at a time.

    ``Analysis(features, clusterer, motion)`` works on stages built on their own; a pipeline's,
    started for its stream as a run starts them, is :class:`stabflow.Chain`'s ``analysis``.
    With a ``bus`` it posts a Warning for every weak or cut frame and a StageData message with
    each frame's pose. Stage failures are
    re-raised as :class:`~stabflow.errors.StageError` naming the stage, its plugin and the frame.
    The path is of the motion model's transform kind (``motion.transform``). With ``exclude``
    (an :class:`Exclusion`), matches starting or ending in an excluded region are dropped
    before the motion model sees them, whatever the feature backend.
    """

    def __init__(self, features: FeatureBackend, clusterer: Clusterer, motion: MotionModel,
                 bus: messages.Bus | None = None, exclude: Exclusion | None = None):
        self.features, self.clusterer, self.motion = features, clusterer, motion
        self.bus = bus
        self.exclude = exclude
        self.kind: type[Transform] = motion.transform
        self.pose: Transform = self.kind.from_params(Transform().params)
        self.weak = self.cuts = 0
        self._first = True

    def detect(self, proxy: Proxy) -> Any:
        """The feature backend's frame-local work; may run on another thread, ahead of step."""
        return call_stage(self.features, f"frame {proxy.index}", self.features.detect, proxy)

    def step(self, proxy: Proxy, detected: Any = DETECT_NOW) -> AnalysisStep:
        """Match ``proxy`` (with what :meth:`detect` found on it, or detect now) against the
        previous frame, estimate the motion, update trust and return the new pose."""
        if detected is DETECT_NOW:
            detected = self.detect(proxy)
        index, features = proxy.index, self.features
        when = f"frame {index}"
        matches = call_stage(features, when, features.match, proxy, detected)
        if self.exclude is not None and len(matches):
            size = proxy.frame_width, proxy.frame_height
            matches = matches.subset(~(self.exclude.covers(matches.prev_xy, *size) |
                                       self.exclude.covers(matches.curr_xy, *size)))
        if self._first:
            self._first = False
            return AnalysisStep(index, matches, None, self.pose)
        estimate = call_stage(self.motion, when, self.motion.estimate, matches, self.clusterer)
        self._check(estimate, index)
        if estimate.status == "cut":
            self.cuts += 1
            call_stage(features, when, features.reset)
        elif not estimate.reliable:
            self.weak += 1
        if estimate.status != "ok":
            self._post(messages.Warning("motion", f"frame {index}: {estimate.status} estimate "
                                        f"({estimate.reason})", index))
        if estimate.n_used:
            call_stage(features, when, features.reward, matches.ids[estimate.used],
                       self.clusterer.trust_increment)
        self.pose = self.kind.from_params(estimate.transform.params @ self.pose.params)
        self._post(messages.StageData("motion", index, {
            "status": estimate.status, "matches": len(matches), "used": estimate.n_used,
            "pose": self.pose.vector.tolist()}))
        return AnalysisStep(index, matches, estimate, self.pose)

    def _check(self, estimate: MotionEstimate, index: int) -> None:
        """An estimate must be of the motion model's declared kind: never projected silently."""
        if not isinstance(estimate, MotionEstimate) or not isinstance(estimate.transform, Transform):
            raise StageError(f"{self.motion} returned {type(estimate).__name__} at frame {index}, "
                             "not a MotionEstimate with a Transform")
        if not self.kind.contains(estimate.transform.params):
            raise StageError(f"{self.motion} returned {estimate.transform!r} at frame {index}, "
                             f"outside its declared kind '{self.kind.kind}'")

    def _post(self, message) -> None:
        if self.bus is not None:
            self.bus.post(message)
