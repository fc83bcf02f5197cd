"""Motion files: what the analysis measured, kept so a clip can be rendered again (with any
smoother and compensator) without analysing it again.

A motion file is JSON (``stabflow analyze IN -o motion.json``)::

    {"format": "stabflow-motion", "version": 1,
     "stream": {"width": 1920, "height": 1080, "fps": "30000/1001", "time_base": "1/90000",
                "frames": 300},
     "transform": "rigid", "components": ["x", "y", "theta"],
     "settings": "<digest of the analysis settings>",
     "frames": [{"pts": 0, "motion": [0, 0, 0], "status": "ok", "matches": 0, "used": 0},
                {"pts": 3003, "motion": [1.2, -0.4, 0.001], "status": "ok", ...}, ...]}

``frames`` are in decoding order, keyed by ``pts`` (in ``time_base`` units; null where the
input has none): ``motion`` is the frame-to-frame transform from the previous frame to this one
as its kind's ``vector`` (for rigid: dx, dy in full-resolution pixels, centre origin, y down;
θ in radians, positive turning +x towards +y), ``status`` ``ok``, ``weak`` or ``cut`` (the
estimate a smoother should not trust), ``matches`` and ``used`` the features matched and those
carrying the estimate. The camera path is the composition of the motions (the first is the
identity). :meth:`Motion.to_csv` writes the same per frame, with the accumulated pose, as CSV;
:func:`read_trf` reads vid.stab's ``vidstabdetect`` result (its text format ``VID.STAB 1``).
"""

from __future__ import annotations

import csv
import json
import os
import re
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path

import cv2
import numpy as np

from .errors import MediaError, UsageError
from .files import write_atomically
from .geometry import KINDS, RigidTransform, Transform

FORMAT, VERSION = "stabflow-motion", 1
VIDSTAB = "VID.STAB"  # the first line of vid.stab's text format, "VID.STAB 1"
STATUSES = ("ok", "weak", "cut")


@dataclass
class Motion:
    """A clip's measured motion: per frame its pts, frame-to-frame motion vector, status and
    feature counts, and the stream it was measured on."""

    kind: type[Transform]
    width: int
    height: int
    fps: Fraction | None
    time_base: Fraction | None
    pts: list = field(default_factory=list)  # int or None per frame
    motions: list = field(default_factory=list)  # (C,) vectors of kind.components
    statuses: list = field(default_factory=list)
    matches: list = field(default_factory=list)
    used: list = field(default_factory=list)
    settings: str = ""

    def __len__(self) -> int:
        return len(self.motions)

    def append(self, pts, motion: Transform, status: str, matches: int, used: int) -> None:
        self.pts.append(pts)
        self.motions.append(self.kind.from_params(motion.params).vector.tolist())
        self.statuses.append(status)
        self.matches.append(int(matches))
        self.used.append(int(used))

    def path(self) -> np.ndarray:
        """(N, C): the accumulated camera path, ``path[t] = motion[t] @ path[t-1]``."""
        pose = self.kind.from_params(Transform().params)
        out = []
        for vector in self.motions:
            pose = self.kind.from_params(self.kind.from_vector(vector).params @ pose.params)
            out.append(pose.vector)
        return np.array(out).reshape(len(self.motions), len(self.kind.components))

    def reliable(self) -> list[bool]:
        return [status == "ok" for status in self.statuses]

    def as_dict(self) -> dict:
        return {"format": FORMAT, "version": VERSION,
                "stream": {"width": self.width, "height": self.height,
                           "fps": None if self.fps is None else str(self.fps),
                           "time_base": None if self.time_base is None else str(self.time_base),
                           "frames": len(self)},
                "transform": self.kind.kind, "components": list(self.kind.components),
                "settings": self.settings,
                "frames": [{"pts": p, "motion": m, "status": s, "matches": n, "used": u}
                           for p, m, s, n, u in zip(self.pts, self.motions, self.statuses,
                                                    self.matches, self.used)]}

    def write(self, path: str | os.PathLike) -> None:
        """Write the JSON file whole (a temporary file renamed): never half a motion file."""
        write_atomically(Path(path), lambda out: json.dump(self.as_dict(), out, indent=1))

    def to_csv(self, path: str | os.PathLike) -> None:
        """One row per frame: index, pts, time (s), status, matches, used, the motion's
        components (``d`` + name) and the accumulated pose's."""
        components = list(self.kind.components)
        poses = self.path()

        def write(out):
            rows = csv.writer(out)
            rows.writerow(["frame", "pts", "seconds", "status", "matches", "used",
                           *[f"d{c}" for c in components], *components])
            for index, (pts, motion) in enumerate(zip(self.pts, self.motions)):
                seconds = "" if pts is None or self.time_base is None else \
                    f"{float(pts * self.time_base):.6f}"
                rows.writerow([index, "" if pts is None else pts, seconds, self.statuses[index],
                               self.matches[index], self.used[index],
                               *[f"{v:.6g}" for v in motion],
                               *[f"{v:.6g}" for v in poses[index]]])

        write_atomically(Path(path), write, newline="")


def is_vidstab(path: str | os.PathLike) -> bool:
    """Whether ``path`` is vid.stab's ``.trf`` (by its first line): reading it needs the
    video's size, which it does not record."""
    try:
        with open(path, "rb") as file:
            return file.read(len(VIDSTAB)) == VIDSTAB.encode()
    except OSError:
        return False


def read(path: str | os.PathLike, size: tuple[int, int] | None = None) -> Motion:
    """A motion file written by :meth:`Motion.write`, or vid.stab's ``.trf`` (known by its first
    line; it needs the video's ``size``, (width, height), which it does not record); every
    problem is one error naming the file and the field."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as error:
        raise MediaError(f"{path}: cannot read ({error.strerror})") from None
    except UnicodeDecodeError:
        raise MediaError(f"{path}: not a motion file (not text)") from None
    if text.startswith(VIDSTAB):
        if size is None:
            raise UsageError(f"{path}: a vid.stab file does not record the video's size: "
                             "give the size of the video it was measured on")
        return read_trf(path, *size)
    try:
        data = json.loads(text)
    except ValueError as error:
        raise MediaError(f"{path}: not a motion file (invalid JSON: {error})") from None
    return _from_dict(data, path)


def _from_dict(data, path: Path) -> Motion:
    def bad(where: str, what: str) -> MediaError:
        return MediaError(f"{path}: {where}: {what}")

    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise bad("format", f"not a stabflow motion file (expected \"{FORMAT}\")")
    if data.get("version") != VERSION:
        raise bad("version", f"{data.get('version')!r} is not supported (this stabflow "
                             f"reads version {VERSION})")
    kind = KINDS.get(data.get("transform"))
    if kind is None:
        raise bad("transform", f"{data.get('transform')!r} is not one of {', '.join(KINDS)}")
    stream = data.get("stream")
    if not isinstance(stream, dict):
        raise bad("stream", "missing")
    try:
        width, height = int(stream["width"]), int(stream["height"])
        fps = None if stream.get("fps") is None else Fraction(stream["fps"])
        base = None if stream.get("time_base") is None else Fraction(stream["time_base"])
    except (KeyError, TypeError, ValueError, ZeroDivisionError) as error:
        raise bad("stream", f"{type(error).__name__}: {error}") from None
    motion = Motion(kind, width, height, fps, base, settings=str(data.get("settings", "")))
    frames = data.get("frames")
    if not isinstance(frames, list) or not frames:
        raise bad("frames", "missing or empty")
    size = len(kind.components)
    for index, frame in enumerate(frames):
        where = f"frames[{index}]"
        if not isinstance(frame, dict):
            raise bad(where, "not an object")
        vector = frame.get("motion")
        if not isinstance(vector, list) or len(vector) != size or not all(
                isinstance(v, (int, float)) and np.isfinite(v) for v in vector):
            raise bad(f"{where}.motion", f"must be {size} finite numbers "
                                         f"({', '.join(kind.components)})")
        status = frame.get("status", "ok")
        if status not in STATUSES:
            raise bad(f"{where}.status", f"{status!r} is not one of {', '.join(STATUSES)}")
        pts = frame.get("pts")
        if pts is not None and not isinstance(pts, int):
            raise bad(f"{where}.pts", "must be an integer or null")
        motion.pts.append(pts)
        motion.motions.append([float(v) for v in vector])
        motion.statuses.append(status)
        motion.matches.append(int(frame.get("matches", 0)))
        motion.used.append(int(frame.get("used", 0)))
    return motion


LOCAL_MOTION = re.compile(r"\(LM (-?\d+) (-?\d+) (-?\d+) (-?\d+) (-?\d+) ([-\d.e+]+) ([-\d.e+]+)\)")


def read_trf(path: str | os.PathLike, width: int, height: int) -> Motion:
    """vid.stab's ``vidstabdetect`` result (``result=FILE``, text format ``VID.STAB 1``): per
    frame, the local motions of its measuring fields (``LM v.x v.y f.x f.y size contrast
    match``: the field centred at f in this frame shows what was at f + v in the previous one,
    top-left pixels). Each frame's motion is a robust rigid fit (RANSAC) of those fields; a
    frame with fewer than three is ``weak`` (identity). Frames are in order, without pts."""
    path = Path(path)
    try:
        lines = path.read_text().splitlines()
    except (OSError, UnicodeDecodeError) as error:
        raise MediaError(f"{path}: cannot read a vid.stab file ({error})") from None
    if not lines or not lines[0].startswith(VIDSTAB):
        raise MediaError(f"{path}: not a vid.stab transforms file (no 'VID.STAB' first line)")
    motion = Motion(RigidTransform, width, height, None, None, settings="vid.stab")
    centre = np.array([(width - 1) / 2.0, (height - 1) / 2.0])
    for number, line in enumerate(lines[1:], start=2):
        if not line.startswith("Frame "):
            continue
        fields = np.array([[float(v) for v in m.groups()[:4]]
                           for m in LOCAL_MOTION.finditer(line)]).reshape(-1, 4)
        if len(fields) < 3:
            motion.append(None, RigidTransform(), "ok" if not len(motion) else "weak",
                          len(fields), 0)
            continue
        current = fields[:, 2:4] - centre
        previous = current + fields[:, 0:2]
        matrix, inliers = cv2.estimateAffinePartial2D(previous, current, method=cv2.RANSAC,
                                                      ransacReprojThreshold=2.0)
        if matrix is None:
            motion.append(None, RigidTransform(), "weak", len(fields), 0)
            continue
        step = RigidTransform(rotation=float(np.arctan2(matrix[1, 0], matrix[0, 0])),
                              translation=matrix[:, 2])
        motion.append(None, step, "ok", len(fields), int(np.count_nonzero(inliers)))
    if not len(motion):
        raise MediaError(f"{path}: no 'Frame' lines")
    return motion
