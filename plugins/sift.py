"""Feature backend ``sift``: OpenCV SIFT on the grey proxy, tracked with ids and trust (paper III-A).

Each frame is detected once; its keypoints and descriptors become the next frame's reference, so
matching costs one distance matrix per frame.
"""

from __future__ import annotations

import cv2
import numpy as np

from stabflow import FeatureBackend, Matches, Property, Proxy, hookimpl


class SiftFeatures(FeatureBackend):
    """SIFT keypoints matched to the previous frame with Lowe's ratio test and a mutual check.

    Orientations are radians in the geometry convention (x right, y down, positive turns +x
    towards +y): OpenCV's ``kp.angle`` grows in that same sense, so ``β = Δangle`` equals the
    frame rotation θ (checked in ``tests/test_chain_sift.py``).
    """

    name = "sift"
    description = "OpenCV SIFT features on the analysis proxy, tracked across frames with trust."
    properties = (
        Property("max_features", int, 500, "strongest keypoints kept per frame (0: no cap)",
                 minimum=0),
        Property("ratio", float, 0.75, "Lowe ratio test: best/second-best descriptor distance",
                 minimum=0.0, maximum=1.0, exclusive_minimum=True),
        Property("mutual", bool, True, "keep a match only if it is also the best in reverse"),
        Property("nominal_trust", float, 1.0, "trust of a newly seen feature", minimum=0.0),
        Property("contrast_threshold", float, 0.02,
                 "SIFT contrast threshold; lower finds more features in flat or dark frames",
                 minimum=0.0, exclusive_minimum=True),
    )
    example = """\
features:
  use: sift
  max_features: 500
  ratio: 0.75
"""

    def __init__(self, **props):
        super().__init__(**props)
        self._sift = cv2.SIFT_create(nfeatures=self.props["max_features"],
                                     contrastThreshold=self.props["contrast_threshold"])
        self.reset()

    def reset(self) -> None:
        self._next_id = 0
        self._prev = None  # (ids, xy, angle, descriptors, trust) of the last frame's features

    def match(self, proxy: Proxy) -> Matches:
        keypoints, descriptors = self._sift.detectAndCompute(proxy.image, None)
        n = len(keypoints)
        if n:
            xy = proxy.to_frame(np.array([kp.pt for kp in keypoints]))
            angle = np.radians(np.array([kp.angle for kp in keypoints]))
        else:
            xy, angle, descriptors = np.empty((0, 2)), np.empty(0), np.empty((0, 128), np.float32)
        curr_index, prev_index = self._match_descriptors(descriptors)

        ids = np.empty(n, np.int64)
        trust = np.full(n, self.props["nominal_trust"])
        fresh = np.ones(n, bool)
        fresh[curr_index] = False
        ids[fresh] = np.arange(self._next_id, self._next_id + np.count_nonzero(fresh))
        self._next_id += int(np.count_nonzero(fresh))

        if self._prev is None:
            self._prev = [ids, xy, angle, descriptors, trust]
            return Matches.empty(detected=n)
        prev_ids, prev_xy, prev_angle, _, prev_trust = self._prev
        ids[curr_index] = prev_ids[prev_index]
        trust[curr_index] = prev_trust[prev_index]
        self._prev = [ids, xy, angle, descriptors, trust]
        return Matches(ids[curr_index], prev_xy[prev_index], xy[curr_index],
                       prev_angle[prev_index], angle[curr_index], trust[curr_index].copy(), n)

    def reward(self, ids: np.ndarray, amount: float) -> None:
        if self._prev is not None and len(ids):
            self._prev[4][np.isin(self._prev[0], ids)] += amount

    def _match_descriptors(self, descriptors: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Indices (current, previous) of accepted matches, from one squared-distance matrix."""
        empty = np.empty(0, np.int64)
        if self._prev is None or len(descriptors) == 0 or len(self._prev[3]) < 2:
            return empty, empty
        prev = self._prev[3]
        dist2 = ((descriptors ** 2).sum(1)[:, None] + (prev ** 2).sum(1)[None, :]
                 - 2.0 * descriptors @ prev.T)
        np.maximum(dist2, 0.0, out=dist2)
        two_best = np.argpartition(dist2, 1, axis=1)[:, :2]
        rows = np.arange(len(descriptors))
        first, second = dist2[rows, two_best[:, 0]], dist2[rows, two_best[:, 1]]
        swap = second < first
        best = np.where(swap, two_best[:, 1], two_best[:, 0])
        best_d2, second_d2 = np.minimum(first, second), np.maximum(first, second)
        keep = best_d2 < (self.props["ratio"] ** 2) * second_d2
        if self.props["mutual"]:
            keep &= np.argmin(dist2, axis=0)[best] == rows
        curr, prev_index = rows[keep], best[keep]
        # Without the mutual check two features may claim one track: the closer one keeps it.
        order = np.argsort(best_d2[keep], kind="stable")
        _, first_claim = np.unique(prev_index[order], return_index=True)
        chosen = np.sort(order[first_claim])
        return curr[chosen], prev_index[chosen]


@hookimpl
def stabflow_register_stages(registry):
    registry.register(SiftFeatures)
