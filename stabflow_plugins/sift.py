"""Feature backend ``sift``: OpenCV SIFT on the grey proxy, tracked with ids and trust (III-A).

Each frame is detected once (``detect``, which the runner overlaps with the previous frame's
matching); its keypoints and descriptors become the next frame's reference, so matching costs
one distance matrix per frame. Keypoints are spread over the frame (:func:`stabflow.features.spread`)
before their descriptors are computed, so a weak scene behind a well-textured subject keeps its
features.
"""

from __future__ import annotations

import cv2
import numpy as np

from stabflow import Property, Proxy, hookimpl
from stabflow.features import Described, DescribedFeatures


class SiftFeatures(DescribedFeatures):
    """SIFT keypoints matched to the previous frame with Lowe's ratio test and a mutual check.

    Orientations are radians in the geometry convention (x right, y down, positive turns +x
    towards +y): OpenCV's ``kp.angle`` grows in that same sense, so ``β = Δangle`` equals the
    frame rotation θ (checked in ``tests/test_chain_features.py``).
    """

    name = "sift"
    description = "OpenCV SIFT features on the analysis proxy, tracked across frames with trust."
    orientation = True
    squared_distances = True
    concurrent_detect = True  # OpenCV's SIFT keeps nothing between calls
    properties = DescribedFeatures.properties + (
        Property("contrast_threshold", float, 0.005,
                 "SIFT contrast threshold; lower finds more features in flat, dark or soft "
                 "regions (the grid quota keeps the strongest of each region)",
                 minimum=0.0, exclusive_minimum=True),
    )
    example = "stages:\n  features: {name: sift, max_features: 500, ratio: 0.75}"

    def __init__(self, **props):
        super().__init__(**props)
        # Without a grid SIFT keeps its strongest max_features itself, in one call with the
        # descriptors; with one, every keypoint is detected and spread before describing.
        grid = self.props["grid"]
        self._sift = cv2.SIFT_create(nfeatures=0 if grid else self.props["max_features"],
                                     contrastThreshold=self.props["contrast_threshold"])

    def detect(self, proxy: Proxy) -> Described:
        """Keypoints and descriptors of one frame (the costly part, and frame-local)."""
        if not self.props["grid"]:
            keypoints, descriptors = self._sift.detectAndCompute(proxy.image, None)
        else:
            keypoints = self.spread_keypoints(proxy, self._sift.detect(proxy.image, None))
            if keypoints:  # OpenCV's compute fails on no keypoints in a 2-pixel-high image
                keypoints, descriptors = self._sift.compute(proxy.image, keypoints)
        if not keypoints:
            descriptors = np.empty((0, 128), np.float32)
        return self.described(proxy, keypoints, descriptors)

    def distances(self, descriptors: np.ndarray, previous: np.ndarray) -> np.ndarray:
        """Squared Euclidean distances from one gemm. OpenCV's gemm, not numpy's: OpenBLAS
        would spin a second core after every call, taking it from the encoder."""
        dist2 = cv2.gemm(descriptors, previous, -2.0, None, 0.0, flags=cv2.GEMM_2_T)
        dist2 += (descriptors ** 2).sum(1)[:, None] + (previous ** 2).sum(1)[None, :]
        return np.maximum(dist2, 0.0, out=dist2)


@hookimpl
def stabflow_register_stages(registry):
    registry.register(SiftFeatures)
