"""The pipeline bus: typed messages that the CLI, the API and tests subscribe to.

Stages and the runner ``post``; subscribers are called synchronously on the posting thread
(the source's warnings come from the decode thread), one message at a time, so a subscriber
must be quick (the CLI's progress bar only redraws).
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any


@dataclass(frozen=True)
class Message:
    source: str  # "runner", or the kind of stage the message is about ("motion", "sink", ...)


@dataclass(frozen=True)
class Progress(Message):
    frame: int  # frames finished so far
    total: int | None  # expected frame count, when the container says
    fps: float
    phase: str  # "analyse" (first pass of a two-pass run), "render", or "live" (a live input)
    latency_ms: float | None = None  # live: what each frame waits, as declared


@dataclass(frozen=True)
class Warning(Message):  # noqa: A001 - the bus's vocabulary, GStreamer-style
    text: str
    frame: int | None = None


@dataclass(frozen=True)
class Note(Message):
    """What the user should know of how a run goes, not a problem: a live input's latency."""

    text: str


@dataclass(frozen=True)
class Error(Message):
    text: str


@dataclass(frozen=True)
class EndOfStream(Message):
    frames: int


@dataclass(frozen=True)
class StageData(Message):
    """Per-frame data a stage wants to publish (e.g. the motion estimate and its status)."""

    frame: int
    data: dict = field(default_factory=dict)


class Bus:
    """Delivers each posted message to the subscribers of its type (or of a base type)."""

    def __init__(self):
        self._subscribers: list[tuple[type, Callable[[Any], None]]] = []
        self._lock = threading.RLock()

    def subscribe(self, callback: Callable[[Any], None], kind: type = Message) -> None:
        self._subscribers.append((kind, callback))

    def unsubscribe(self, callback: Callable[[Any], None]) -> None:
        self._subscribers = [(k, c) for k, c in self._subscribers if c is not callback]

    def post(self, message: Message) -> None:
        with self._lock:
            for kind, callback in list(self._subscribers):
                if isinstance(message, kind):
                    callback(message)
