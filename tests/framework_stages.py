"""Test stages for the framework's contracts: caps, transform kinds, stages that misbehave."""

import cv2
import numpy as np

import stabflow
from stabflow import MotionEstimate, Property, SimilarityTransform, Transform

SEEN_CAPS = []  # every Caps a `caps-recorder` smoother was started with


class CapsRecorder(stabflow.Smoother):
    name = "caps-recorder"
    description = "Desired path = measured path; records the caps it was started with."

    def start(self, caps):
        super().start(caps)
        SEEN_CAPS.append(caps)

    def push(self, pose, reliable=True):
        return [pose]


class Homography(stabflow.MotionModel):
    name = "homography-lsq"
    description = "A homography fitted to every match by RANSAC (cv2.findHomography)."
    transform = Transform

    def estimate(self, matches, clusterer):
        if len(matches) < 8:
            return MotionEstimate.fallback(len(matches), "weak", "too few matches")
        matrix, inliers = cv2.findHomography(matches.prev_xy, matches.curr_xy, cv2.RANSAC, 1.0)
        return MotionEstimate(Transform(matrix), inliers.ravel() == 1)


class Liar(stabflow.MotionModel):
    name = "liar"
    description = "Declares rigid motion but returns a zoom."

    def estimate(self, matches, clusterer):
        return MotionEstimate(SimilarityTransform(scale=1.01), np.zeros(len(matches), bool))


class Zoom(stabflow.MotionModel):
    name = "zoom"
    description = "Declares and returns similarity motion (a constant zoom)."
    transform = SimilarityTransform

    def estimate(self, matches, clusterer):
        return MotionEstimate(SimilarityTransform(scale=1.001), np.zeros(len(matches), bool))


class NotANumber(stabflow.Smoother):
    name = "nan"
    description = "Releases NaN poses from a chosen frame on."
    properties = (Property("from_frame", int, 3, "first frame released as NaN", minimum=0),)

    def __init__(self, **props):
        super().__init__(**props)
        self.count = 0

    def push(self, pose, reliable=True):
        self.count += 1
        bad = self.count > self.props["from_frame"]
        return [np.full_like(pose, np.nan) if bad else pose]


class Shrink(stabflow.Compensator):
    name = "shrink"
    description = "Returns a picture half the input's size."

    def compensate(self, picture, warp):
        planes = [plane[::2, ::2] for plane in picture.planes]
        return stabflow.Picture(planes, picture.scales, picture.width // 2, picture.height // 2,
                                picture.black, picture.depth)


@stabflow.hookimpl
def stabflow_register_stages(registry):
    for stage in (CapsRecorder, Homography, Liar, Zoom, NotANumber, Shrink):
        registry.register(stage)
