"""What a run counts as it goes: each phase's frames (:class:`Progress`, where a requested stop
takes effect) and the compensator's framing figures for the summary (:class:`Framing`)."""

from __future__ import annotations

import threading
import time

import numpy as np

from .. import bus as messages
from ..errors import check_stop


class Progress:
    """A phase's frames: each one done is a progress message on the bus and the point where a
    requested stop ends the run (between frames, where the run's cleanup can take over)."""

    def __init__(self, bus: messages.Bus, total: int | None, phase: str,
                 stop: threading.Event | None):
        self.bus, self.total, self.phase, self.stop = bus, total, phase, stop
        self.count = 0
        self.started = time.perf_counter()

    def step(self) -> None:
        check_stop(self.stop)
        self.count += 1
        elapsed = time.perf_counter() - self.started
        self.bus.post(messages.Progress("runner", self.count, self.total,
                                        self.count / elapsed if elapsed else 0.0, self.phase))


class Framing:
    """Running figures of the compensator's per-frame ``crop`` and ``border`` (StageData),
    for the summary: constant memory whatever the length."""

    def __init__(self):
        self.stats = {key: [0, 0.0, np.inf, -np.inf] for key in ("crop", "border")}

    def collect(self, message: messages.StageData) -> None:
        if message.source != "compensator":
            return
        for key, stats in self.stats.items():
            if key in message.data:
                value = float(message.data[key])
                stats[0] += 1
                stats[1] += value
                stats[2], stats[3] = min(stats[2], value), max(stats[3], value)

    def summary(self) -> tuple[dict | None, dict | None]:
        (crops, crop_sum, crop_min, crop_max), (borders, border_sum, _, border_max) = \
            self.stats.values()
        crop = {"min": crop_min, "mean": crop_sum / crops, "max": crop_max} if crops else None
        border = {"mean": border_sum / borders, "max": border_max} if borders else None
        return crop, border
