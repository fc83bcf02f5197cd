"""Feature backend ``sift``: OpenCV SIFT on the grey proxy, tracked with ids and trust (III-A).

Each frame is detected once (``detect``, which the runner overlaps with the previous frame's
matching); its keypoints and descriptors become the next frame's reference, so matching costs
one distance matrix per frame. Keypoints are spread over the frame (:func:`stabflow.features.spread`)
before their descriptors are computed, so a weak scene behind a well-textured subject keeps its
features.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from stabflow import FeatureBackend, Matches, Property, Proxy, hookimpl
from stabflow.features import spread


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
        Property("contrast_threshold", float, 0.005,
                 "SIFT contrast threshold; lower finds more features in flat, dark or soft "
                 "regions (the grid quota keeps the strongest of each region)",
                 minimum=0.0, exclusive_minimum=True),
        Property("grid", int, 8, "columns of the grid keypoints are spread over (rows keep the "
                 "cells square): each cell keeps its strongest up to an equal share of "
                 "max_features; 0: the strongest frame-wide", minimum=0),
    )
    example = "stages:\n  features: {name: sift, max_features: 500, ratio: 0.75}"

    def __init__(self, **props):
        super().__init__(**props)
        # Without a grid SIFT keeps its strongest max_features itself, in one call with the
        # descriptors; with one, every keypoint is detected and spread before describing.
        grid = self.props["grid"]
        self._sift = cv2.SIFT_create(nfeatures=0 if grid else self.props["max_features"],
                                     contrastThreshold=self.props["contrast_threshold"])
        self._next_id = 0  # ids stay unique over the stage's life, across resets
        self._previous: _Features | None = None

    def reset(self) -> None:
        """A scene cut: the current frame's features restart as new tracks at nominal trust,
        so the next frame already has something to match."""
        if self._previous is not None:
            n = len(self._previous.ids)
            self._previous.ids = np.arange(self._next_id, self._next_id + n)
            self._previous.trust = np.full(n, self.props["nominal_trust"])
            self._next_id += n

    def detect(self, proxy: Proxy) -> _Features:
        """Keypoints and descriptors of one frame (the costly part, and frame-local)."""
        if not self.props["grid"]:
            keypoints, descriptors = self._sift.detectAndCompute(proxy.image, None)
        else:
            keypoints = self._sift.detect(proxy.image, None)
        if keypoints and self.props["grid"]:
            height, width = proxy.image.shape
            xy = cv2.KeyPoint_convert(keypoints) - [(width - 1) / 2.0, (height - 1) / 2.0]
            keep = spread(xy, [kp.response for kp in keypoints], width, height,
                          self.props["max_features"], self.props["grid"])
            keypoints = [keypoints[i] for i in keep]
            keypoints, descriptors = self._sift.compute(proxy.image, keypoints)
        n = len(keypoints)
        if n:
            xy = proxy.to_frame(cv2.KeyPoint_convert(keypoints))
            angle = np.radians(np.array([kp.angle for kp in keypoints]))
        else:
            xy, angle, descriptors = np.empty((0, 2)), np.empty(0), np.empty((0, 128), np.float32)
        return _Features(np.empty(n, np.int64), xy, angle, descriptors,
                         np.full(n, self.props["nominal_trust"]))

    def match(self, proxy: Proxy, detected: _Features) -> Matches:
        current, n = detected, len(detected.ids)
        previous, self._previous = self._previous, current
        curr_index, prev_index = self._match_descriptors(current.descriptors, previous)

        fresh = np.ones(n, bool)
        fresh[curr_index] = False
        new_ids = np.count_nonzero(fresh)
        current.ids[fresh] = np.arange(self._next_id, self._next_id + new_ids)
        self._next_id += int(new_ids)
        if previous is None:
            return Matches.empty(detected=n)
        current.ids[curr_index] = previous.ids[prev_index]
        current.trust[curr_index] = previous.trust[prev_index]
        return Matches(current.ids[curr_index], previous.xy[prev_index], current.xy[curr_index],
                       previous.angle[prev_index], current.angle[curr_index],
                       current.trust[curr_index], n)

    def reward(self, ids: np.ndarray, amount: float) -> None:
        if self._previous is not None and len(ids):
            self._previous.trust[np.isin(self._previous.ids, ids)] += amount

    def _match_descriptors(self, descriptors: np.ndarray, previous: "_Features | None"):
        """Indices (current, previous) of accepted matches, from one squared-distance matrix."""
        empty = np.empty(0, np.int64)
        if previous is None or len(descriptors) == 0 or len(previous.descriptors) < 2:
            return empty, empty
        prev = previous.descriptors
        # OpenCV's gemm, not numpy's: OpenBLAS would spin a second core after every call,
        # taking it from the encoder (measured: 6.7 CPU-s over a 164-frame 1080p clip).
        dist2 = cv2.gemm(descriptors, prev, -2.0, None, 0.0, flags=cv2.GEMM_2_T)
        dist2 += (descriptors ** 2).sum(1)[:, None] + (prev ** 2).sum(1)[None, :]
        np.maximum(dist2, 0.0, out=dist2)
        two_best = np.argpartition(dist2, 1, axis=1)[:, :2]  # column 0 holds the nearest
        rows = np.arange(len(descriptors))
        best = two_best[:, 0]
        best_d2, second_d2 = dist2[rows, best], dist2[rows, two_best[:, 1]]
        keep = best_d2 < (self.props["ratio"] ** 2) * second_d2
        if self.props["mutual"]:
            keep &= np.argmin(dist2, axis=0)[best] == rows
        curr, prev_index = rows[keep], best[keep]
        # Without the mutual check two features may claim one track: the closer one keeps it.
        order = np.argsort(best_d2[keep], kind="stable")
        _, first_claim = np.unique(prev_index[order], return_index=True)
        chosen = np.sort(order[first_claim])
        return curr[chosen], prev_index[chosen]


@dataclass
class _Features:
    """One frame's features: the reference the next frame is matched against."""

    ids: np.ndarray
    xy: np.ndarray
    angle: np.ndarray
    descriptors: np.ndarray
    trust: np.ndarray


@hookimpl
def stabflow_register_stages(registry):
    registry.register(SiftFeatures)
