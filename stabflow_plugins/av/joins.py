"""MPEG-TS joins: timestamps read across the discontinuities of a container that may have them
(segments joined with cat, a broadcast's splices), as ffmpeg reads them."""

from __future__ import annotations

from pathlib import Path

import av

from stabflow.bus import Warning as BusWarning

# A jump in a stream's timestamps that is read across, as ffmpeg's dts_delta_threshold: any
# jump of more than this, or back by more than a tenth of a second.
DISCONTINUITY = 10.0


class Joined:
    """Timestamps read across the discontinuities of a container that may have them (MPEG-TS
    files joined with cat restart their clock), as ffmpeg does: when a packet's dts jumps from
    where its stream's next one was due, every later packet of every stream is shifted by the
    jump. Each stream finds the join on its own (the first to cross it sets the shift, the
    others add what they still lack), so every stream stays in order."""

    def __init__(self, path: Path, post):
        self.path, self._post = path, post
        self.offset = 0.0  # seconds added to every timestamp read
        self._join = None  # where the last join was found, seconds: the others find it near
        self._next: dict[int, float] = {}  # stream index -> its next dts due, seconds
        self._read: dict[int, float] = {}  # stream index -> its last dts as read, seconds
        self._step: dict[int, float] = {}  # stream index -> its shortest step forward, s

    @classmethod
    def of(cls, container, path: Path, post) -> "Joined | None":
        """A reader of ``container``'s joins, or None for a format without discontinuities."""
        if not container.format.flags & av.format.Flags.ts_discont.value:
            return None
        return cls(path, post)

    def shift(self, packet: av.Packet) -> None:
        if packet.dts is None or not packet.time_base:
            return
        base, index = packet.time_base, packet.stream.index
        read = float(packet.dts * base)
        if read > self._read.get(index, read):
            step = read - self._read[index]
            self._step[index] = min(step, self._step.get(index, step))
        self._read[index] = read
        dts = read + self.offset
        # Only a continuous stream tells a join: subtitles come when there is something to say.
        due = self._next.get(index) if packet.stream.type in ("video", "audio") else None
        if due is not None and (abs(dts - due) > DISCONTINUITY or dts < due - 0.1):
            if self._join is None or abs(due - self._join) > 1.0:
                self._post(BusWarning("source", f"{self.path}: its timestamps jump by "
                                      f"{dts - due:+.3f} s at {due:.3f} s; read on as one "
                                      "timeline"))
                self._join = due
            self.offset += due - dts
            dts = due
        if self.offset:
            ticks = round(self.offset / base)
            packet.dts += ticks
            if packet.pts is not None:
                packet.pts += ticks
        # How long the packet lasts: its duration, else (MPEG-TS leaves a video packet's 0)
        # the stream's shortest step forward as read (no shift changes it, no gap in the
        # stream lengthens it, so a stream read in order is never taken for one jumping back).
        length = float(packet.duration * base) if packet.duration else \
            self._step.get(index, 0.0)
        self._next[index] = dts + length
