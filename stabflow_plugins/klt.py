"""Feature backend ``klt``: Shi-Tomasi corners tracked by pyramidal Lucas-Kanade (OpenCV).

No descriptors: each track's corner is followed from frame to frame by optical flow, kept only
if tracking it back lands where it started (the forward-backward check), and new corners are
detected where tracks die (away from the live ones, spread over the frame by
:func:`stabflow.features.spread`). Tracks keep their ids and trust, so the clusterers and the
trust logic work as with ``sift``. Corners have no orientation: matches carry NaN angles and
the motion models work from point geometry. Nothing is frame-local (OpenCV's Python binding
does not take prebuilt pyramids), so ``detect`` is the base class's no-op.
"""

from __future__ import annotations

import cv2
import numpy as np

from stabflow import FeatureBackend, Matches, Property, Proxy, hookimpl
from stabflow.features import spread

POOL = 4  # corners found per corner wanted, before they are spread over the grid
REFILL = 0.9  # below this share of max_features live, new corners are detected
LK_STOP = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 20, 0.03)


class KltFeatures(FeatureBackend):
    """Lucas-Kanade tracks of Shi-Tomasi corners, topped up to ``max_features`` when fewer
    than ``REFILL`` of them live."""

    name = "klt"
    description = ("Shi-Tomasi corners tracked by pyramidal Lucas-Kanade with a forward-backward "
                   "check, topped up where tracks die; the fastest backend, no orientation.")
    properties = (
        Property("max_features", int, 400, "live tracks kept (new corners top them up when "
                 "fewer than 90 % live)", minimum=8),
        Property("grid", int, 8, "columns of the grid new corners are spread over (rows keep "
                 "the cells square), each cell with an equal quota; 0: the strongest "
                 "frame-wide", minimum=0),
        Property("quality", float, 0.001, "Shi-Tomasi quality level: least corner response, "
                 "as a share of the frame's strongest (low, so weak regions have corners: the "
                 "grid quota keeps the best of each)", minimum=0.0, maximum=1.0,
                 exclusive_minimum=True),
        Property("min_distance", float, 4.0, "least distance between corners, proxy pixels",
                 minimum=0.0),
        Property("window", int, 15, "Lucas-Kanade window side, proxy pixels", minimum=3,
                 maximum=101),
        Property("levels", int, 3, "pyramid levels above the proxy (each halves it): the "
                 "largest motion tracked is about window × 2^levels / 2 pixels", minimum=0,
                 maximum=8),
        Property("fb_threshold", float, 0.5, "largest forward-backward error of a kept track, "
                 "proxy pixels", minimum=0.0, exclusive_minimum=True),
        Property("nominal_trust", float, 1.0, "trust of a new track", minimum=0.0),
    )
    example = "stages:\n  features: {name: klt, max_features: 400, fb_threshold: 0.5}"

    def __init__(self, **props):
        super().__init__(**props)
        self._next_id = 0  # ids stay unique over the stage's life, across resets
        self._proxy: Proxy | None = None  # the previous frame's
        self._ids = np.empty(0, np.int64)
        self._points = np.empty((0, 2), np.float32)  # proxy pixels
        self._trust = np.empty(0)

    def match(self, proxy: Proxy, detected) -> Matches:
        previous, self._proxy = self._proxy, proxy
        if previous is None or not len(self._ids):
            self._top_up(proxy)
            return Matches.empty(detected=len(self._ids))
        attempted = len(self._ids)
        good, tracked = self._track(previous.image, proxy.image, self._points)
        nan = np.full(np.count_nonzero(good), np.nan)
        matches = Matches(self._ids[good], previous.to_frame(self._points[good]),
                          proxy.to_frame(tracked[good]), nan, nan, self._trust[good].copy(),
                          attempted)
        self._ids, self._points, self._trust = self._ids[good], tracked[good], self._trust[good]
        self._top_up(proxy)
        return matches

    def reward(self, ids: np.ndarray, amount: float) -> None:
        if len(ids):
            self._trust[np.isin(self._ids, ids)] += amount

    def reset(self) -> None:
        """A scene cut: what survived tracking across it is dropped, and the current frame's
        corners start new tracks at nominal trust."""
        self._ids, self._points = np.empty(0, np.int64), np.empty((0, 2), np.float32)
        self._trust = np.empty(0)
        if self._proxy is not None:
            self._top_up(self._proxy)

    def _track(self, previous: np.ndarray, current: np.ndarray, points: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray]:
        """(kept mask, tracked points): forward flow, then back; a track is kept where both
        succeed, the return lands within ``fb_threshold`` and the point stays in the frame."""
        size, levels = (self.props["window"],) * 2, self.props["levels"]
        start = points.reshape(-1, 1, 2)
        ahead, found, _ = cv2.calcOpticalFlowPyrLK(previous, current, start, None, winSize=size,
                                                   maxLevel=levels, criteria=LK_STOP)
        back, returned, _ = cv2.calcOpticalFlowPyrLK(current, previous, ahead, None,
                                                     winSize=size, maxLevel=levels,
                                                     criteria=LK_STOP)
        ahead, back = ahead.reshape(-1, 2), back.reshape(-1, 2)
        height, width = current.shape
        inside = ((ahead[:, 0] >= 0) & (ahead[:, 0] <= width - 1)
                  & (ahead[:, 1] >= 0) & (ahead[:, 1] <= height - 1))
        error = np.linalg.norm(back - points, axis=1)
        good = (found.ravel() == 1) & (returned.ravel() == 1) & inside
        good &= error <= self.props["fb_threshold"]
        return good, ahead

    def _top_up(self, proxy: Proxy) -> None:
        """New tracks at nominal trust away from the live ones, up to ``max_features``; skipped
        while at least ``REFILL`` of them live (detecting costs as much as tracking)."""
        wanted = self.props["max_features"] - len(self._ids)
        if wanted <= 0 or len(self._ids) >= REFILL * self.props["max_features"]:
            return
        image = proxy.image
        height, width = image.shape
        spacing = self.props["min_distance"]
        # No new corner within min_distance of a live track: dilate the tracks' pixels.
        taken = np.zeros(image.shape, np.uint8)
        pixels = np.clip(np.round(self._points).astype(np.int64), 0, [width - 1, height - 1])
        taken[pixels[:, 1], pixels[:, 0]] = 255
        radius = max(1, round(spacing))
        disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))
        mask = cv2.bitwise_not(cv2.dilate(taken, disc))
        corners = cv2.goodFeaturesToTrack(image, wanted * POOL, self.props["quality"], spacing,
                                          mask=mask)
        if corners is None:
            return
        corners = corners.reshape(-1, 2)
        centred = corners - [(width - 1) / 2.0, (height - 1) / 2.0]
        # goodFeaturesToTrack returns the strongest first: rank is strength.
        keep = spread(centred, -np.arange(len(corners)), width, height, wanted,
                      self.props["grid"])
        n = len(keep)
        self._ids = np.concatenate([self._ids, np.arange(self._next_id, self._next_id + n)])
        self._next_id += n
        self._points = np.concatenate([self._points, corners[keep].astype(np.float32)])
        self._trust = np.concatenate([self._trust, np.full(n, self.props["nominal_trust"])])


@hookimpl
def stabflow_register_stages(registry):
    registry.register(KltFeatures)
