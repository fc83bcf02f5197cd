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
                 stop: threading.Event | None, latency_ms: float | None = None):
        self.bus, self.total, self.phase, self.stop = bus, total, phase, stop
        self.latency_ms = latency_ms
        self.count = 0
        self.started = time.perf_counter()

    def step(self) -> None:
        check_stop(self.stop)
        self.count += 1
        elapsed = time.perf_counter() - self.started
        self.bus.post(messages.Progress("runner", self.count, self.total,
                                        self.count / elapsed if elapsed else 0.0, self.phase,
                                        self.latency_ms))


class Framing:
    """Running figures of the compensator's per-frame ``crop`` and ``border`` and the fill's
    ``filled`` (StageData), for the summary: constant memory whatever the length. The fill
    speaks only of frames it filled; its mean is over every frame."""

    KEYS = {"crop": "compensator", "border": "compensator", "filled": "fill"}

    def __init__(self):
        self.stats = {key: [0, 0.0, np.inf, -np.inf] for key in self.KEYS}

    def collect(self, message: messages.StageData) -> None:
        for key, stats in self.stats.items():
            if message.source == self.KEYS[key] and key in message.data:
                value = float(message.data[key])
                stats[0] += 1
                stats[1] += value
                stats[2], stats[3] = min(stats[2], value), max(stats[3], value)

    def summary(self) -> tuple[dict | None, dict | None, dict | None]:
        (crops, crop_sum, crop_min, crop_max), (borders, border_sum, _, border_max), \
            (fills, filled_sum, _, filled_max) = self.stats.values()
        crop = {"min": crop_min, "mean": crop_sum / crops, "max": crop_max} if crops else None
        border = {"mean": border_sum / borders, "max": border_max} if borders else None
        filled = {"mean": filled_sum / max(borders, fills), "max": filled_max} if fills else None
        return crop, border, filled
