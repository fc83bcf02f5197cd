"""The bytes of decoded pictures a run may hold (:class:`FrameBudget`, ``analysis.memory``).

What the runner holds of decoded pictures is bounded in bytes, not frames: a queue takes fewer
frames the larger they are, and a smoother whose lookahead would hold more than the budget
allows gets two passes instead (the clip is decoded twice; nothing but the path is kept in
between).
"""

from __future__ import annotations

from dataclasses import dataclass

from ..media import Picture

MIB = 1 << 20


@dataclass(frozen=True)
class FrameBudget:
    """The bytes of decoded pictures a run may hold (``analysis.memory`` MiB), and their shares:
    each queue between the run's threads up to :attr:`queue` bytes (an eighth; an empty queue
    takes one item however large, so frames larger than that pass one at a time), and the
    smoother's lookahead up to :attr:`lookahead` (half). Besides, each thread holds the item it
    works on. A single-pass run holds at most three queues and the lookahead: the budget. In a
    two-pass run the first pass queues frames in one queue and proxies in the other, the second
    pass frames in two queues.

    At the default 64 MiB a queue takes the ``analysis.queue`` frames (8) up to 960x720
    yuv420p, two 1080p frames (3 MiB each), one 4K frame (12 MiB); a lookahead of 48 frames
    stays in one pass up to 720x576, at 1080p it takes two passes."""

    total: int

    @classmethod
    def from_analysis(cls, analysis: dict) -> "FrameBudget":
        return cls(max(1, round(analysis["memory"] * MIB)))

    @property
    def queue(self) -> int:
        return self.total // 8

    @property
    def lookahead(self) -> int:
        return self.total // 2

    def holds(self, held: int) -> bool:
        """Whether the lookahead's share holds ``held`` bytes (the smoother's lookahead, the
        fill's window and the frame being analysed)."""
        return held <= self.lookahead


def picture_bytes(picture: Picture) -> int:
    """The bytes of a picture's samples (its planes' ``nbytes``)."""
    return sum(int(plane.nbytes) for plane in picture.planes)
