"""Real, simple stages of every kind, loaded as a plugin file the way a user's plugin would be.

``lk`` tracks a grid with pyramidal Lucas-Kanade; ``everyone`` clusters every value together;
``median-shift`` takes the median displacement; ``identity`` asks for the camera path unchanged
(no correction) and ``still`` for no motion at all; ``shift`` applies only translation.
"""

import dataclasses

import cv2
import numpy as np

import stabflow
from stabflow import Clustering, MotionEstimate, Property, TranslationTransform


class LucasKanade(stabflow.FeatureBackend):
    name = "lk"
    description = "Grid points tracked by pyramidal Lucas-Kanade optical flow."
    properties = (Property("step", int, 8, "grid spacing in proxy pixels", minimum=2),)

    def __init__(self, **props):
        super().__init__(**props)
        self.previous = None

    def match(self, proxy, detected):
        image, previous, self.previous = proxy.image, self.previous, proxy.image
        if previous is None:
            return stabflow.Matches.empty()
        step = self.props["step"]
        ys, xs = np.mgrid[step:image.shape[0] - step:step, step:image.shape[1] - step:step]
        points = np.column_stack([xs.ravel(), ys.ravel()]).astype(np.float32)
        moved, ok, _ = cv2.calcOpticalFlowPyrLK(previous, image, points, None)
        ok = ok.ravel() == 1
        n = int(ok.sum())
        nan = np.full(n, np.nan)
        return stabflow.Matches(np.arange(n), proxy.to_frame(points[ok]), proxy.to_frame(moved[ok]),
                                nan, nan, np.ones(n), len(points))


class Everyone(stabflow.Clusterer):
    name = "everyone"
    description = "One cluster holding every value."

    def cluster(self, values, trust):
        n = len(values)
        return Clustering(np.ones(n, bool), values.mean(axis=0), np.ones((n, 1)), 0)


class Translation(stabflow.MotionModel):
    name = "median-shift"
    description = "Median displacement of the clustered matches."
    transform = TranslationTransform

    def estimate(self, matches, clusterer):
        if len(matches) < 3:
            return MotionEstimate.fallback(len(matches), "weak", f"{len(matches)} matches")
        delta = matches.curr_xy - matches.prev_xy
        members = clusterer.cluster(delta, matches.trust).members
        dx, dy = np.median(delta[members], axis=0)
        return MotionEstimate(TranslationTransform(translation=(dx, dy)), members)


class Identity(stabflow.Smoother):
    name = "identity"
    description = "Desired path = measured path: no correction."

    def push(self, pose, reliable=True):
        return [pose]


class Still(stabflow.Smoother):
    name = "still"
    description = "Desired path = no motion: lock the first frame's view."

    def push(self, pose, reliable=True):
        return [np.zeros_like(pose)]


class Shift(stabflow.Compensator):
    name = "shift"
    description = "Integer-pixel translation of every plane (rotation ignored)."

    def compensate(self, picture, warp):
        dx, dy = warp.params[0, 2], warp.params[1, 2]
        planes = []
        for plane, (sx, sy) in zip(picture.planes, picture.scales):
            planes.append(np.roll(plane, (-round(dy * sy), -round(dx * sx)), axis=(0, 1)))
        return dataclasses.replace(picture, planes=planes)


@stabflow.hookimpl
def stabflow_register_stages(registry):
    for stage in (LucasKanade, Everyone, Translation, Identity, Still, Shift):
        registry.register(stage)
