"""Regions of the frame never used for motion (``analysis.exclude`` and
``analysis.exclude_mask``): their validation and the :class:`Exclusion` the analysis applies."""

from __future__ import annotations

import cv2
import numpy as np

from .errors import ConfigError
from .suggest import shown


def check_regions(regions: list, path: str) -> None:
    """Each region must be ``[x, y, width, height]``, numbers in shares of the frame: x and y in
    [0, 1), width and height in (0, 1]."""
    for index, region in enumerate(regions):
        where = f"{path}[{index}]"
        if not isinstance(region, list) or len(region) != 4 or not all(
                isinstance(v, (int, float)) and not isinstance(v, bool) for v in region):
            raise ConfigError(where, f"must be [x, y, width, height] (numbers), got "
                              f"{shown(region)}")
        x, y, width, height = region
        if not (0 <= x < 1 and 0 <= y < 1 and 0 < width <= 1 and 0 < height <= 1):
            raise ConfigError(where, "x and y must be in [0, 1) and width and height in (0, 1] "
                              f"(shares of the frame), got {shown(region)}")


def read_mask(path: str, key: str) -> np.ndarray:
    """The mask image as an (h, w) bool array (light pixels: excluded), or a ConfigError."""
    try:
        data = np.fromfile(path, np.uint8)  # imdecode: any path, and no OpenCV log line
    except OSError as error:
        raise ConfigError(key, f"cannot read '{path}': {error.strerror or error}") from None
    image = cv2.imdecode(data, cv2.IMREAD_GRAYSCALE) if len(data) else None
    if image is None:
        raise ConfigError(key, f"cannot read '{path}' as an image")
    return image > 127


class Exclusion:
    """Regions of the frame never used for motion: rectangles ``[x, y, width, height]`` in
    shares of the frame from its top-left corner, and/or a mask (an (h, w) bool array, True:
    excluded) stretched over the frame. Points are centre-origin, as everywhere."""

    def __init__(self, regions=(), mask: np.ndarray | None = None):
        self.regions = np.array(regions, dtype=np.float64).reshape(-1, 4)
        self.mask = mask

    @classmethod
    def from_analysis(cls, analysis: dict) -> "Exclusion | None":
        """From a pipeline's ``analysis`` section; None when it excludes nothing."""
        path = analysis.get("exclude_mask")
        mask = read_mask(path, "analysis.exclude_mask") if path else None
        regions = analysis.get("exclude") or ()
        return cls(regions, mask) if len(regions) or mask is not None else None

    def covers(self, points: np.ndarray, width: int, height: int) -> np.ndarray:
        """(N,) bool: which points of a ``width`` x ``height`` frame lie in an excluded region."""
        points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        share = (points + [width / 2.0, height / 2.0]) / [width, height]  # 0..1 from top-left
        covered = np.zeros(len(points), bool)
        for x, y, w, h in self.regions:
            covered |= ((share[:, 0] >= x) & (share[:, 0] < x + w) &
                        (share[:, 1] >= y) & (share[:, 1] < y + h))
        if self.mask is not None:
            rows, columns = self.mask.shape
            column = np.clip((share[:, 0] * columns).astype(np.int64), 0, columns - 1)
            row = np.clip((share[:, 1] * rows).astype(np.int64), 0, rows - 1)
            covered |= self.mask[row, column]
        return covered
