"""Feature backend ``orb``: OpenCV ORB (oriented FAST keypoints, rotated BRIEF descriptors) on the
grey proxy, matched by Hamming distance and tracked with ids and trust like ``sift``.

Binary descriptors are far cheaper to compute and compare than SIFT's; ORB's orientation (the
intensity centroid's direction) feeds SIFT-ME's β as SIFT's does, less precisely, and the motion
models' refit on points does not depend on it.
"""

from __future__ import annotations

import cv2
import numpy as np

from stabflow import Property, Proxy, hookimpl
from stabflow.features import Described, DescribedFeatures

PATCH = 19  # px on the proxy: the descriptor's patch, and the border ORB leaves unused
SUBPIXEL = 3  # half-window of the sub-pixel refinement, proxy pixels
SUBPIXEL_STOP = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 10, 0.01)
POOL = 4  # with a grid, ORB keeps this many times max_features before they are spread


class OrbFeatures(DescribedFeatures):
    """ORB keypoints matched to the previous frame with a ratio test on Hamming distances.

    Orientations are radians in the geometry convention: ORB's ``kp.angle`` is the direction of
    the patch's intensity centroid in image coordinates (x right, y down), so ``β = Δangle``
    is the frame rotation θ, as for ``sift`` (checked in ``tests/test_chain_features.py``).
    """

    name = "orb"
    description = ("OpenCV ORB features (binary descriptors, Hamming matching) on the analysis "
                   "proxy, tracked across frames with trust; faster than sift.")
    orientation = True
    properties = DescribedFeatures.properties + (
        Property("fast_threshold", int, 8, "FAST corner threshold in grey levels; lower finds "
                 "corners in flat or soft regions (the grid quota keeps the strongest of each)",
                 minimum=1, maximum=255),
        Property("levels", int, 4, "pyramid levels, each 1/1.2 the size of the one above",
                 minimum=1, maximum=16),
    )
    example = "stages:\n  features: {name: orb, max_features: 500, fast_threshold: 8}"

    def __init__(self, **props):
        super().__init__(**props)
        count = self.props["max_features"] or 100000
        self._orb = cv2.ORB_create(nfeatures=count * POOL if self.props["grid"] else count,
                                   scaleFactor=1.2, nlevels=self.props["levels"],
                                   edgeThreshold=PATCH, patchSize=PATCH,
                                   fastThreshold=self.props["fast_threshold"])

    def detect(self, proxy: Proxy) -> Described:
        keypoints = self._orb.detect(proxy.image, None)
        if self.props["grid"]:
            keypoints = self.spread_keypoints(proxy, keypoints)
        keypoints, descriptors = self._orb.compute(proxy.image, keypoints)
        if not keypoints:
            return self.described(proxy, keypoints, np.empty((0, 32), np.uint8))
        found = self.described(proxy, keypoints, descriptors)
        # FAST finds corners to the pixel of their pyramid level: refine them to a tenth.
        corners = cv2.KeyPoint_convert(keypoints).reshape(-1, 1, 2)
        cv2.cornerSubPix(proxy.image, corners, (SUBPIXEL, SUBPIXEL), (-1, -1), SUBPIXEL_STOP)
        found.xy = proxy.to_frame(corners.reshape(-1, 2))
        return found

    def distances(self, descriptors: np.ndarray, previous: np.ndarray) -> np.ndarray:
        """Hamming distances from one gemm on the descriptors' bits: |a − b| = Σa + Σb − 2a·b.
        (OpenCV's batchDistance would do it, but its Python binding insists on K nearest.)"""
        a = np.unpackbits(descriptors, axis=1).astype(np.float32)
        b = np.unpackbits(previous, axis=1).astype(np.float32)
        distance = cv2.gemm(a, b, -2.0, None, 0.0, flags=cv2.GEMM_2_T)
        distance += a.sum(1)[:, None] + b.sum(1)[None, :]
        return distance


@hookimpl
def stabflow_register_stages(registry):
    registry.register(OrbFeatures)
