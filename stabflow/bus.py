"""The pipeline bus: typed messages that the CLI, the API and tests subscribe to.

Stages and the runner ``post``; subscribers are called synchronously on the posting thread, so
a subscriber must be quick (the CLI's progress bar only redraws).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any


@dataclass(frozen=True)
class Message:
    source: str  # "runner" or the stage name that posted it


@dataclass(frozen=True)
class Progress(Message):
    frame: int  # frames finished so far
    total: int | None  # expected frame count, when the container says
    fps: float
    phase: str  # "analyse" (first pass of a two-pass run) or "render"


@dataclass(frozen=True)
class Warning(Message):  # noqa: A001 - the bus's vocabulary, GStreamer-style
    text: str
    frame: int | None = None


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

    def subscribe(self, callback: Callable[[Any], None], kind: type = Message) -> None:
        self._subscribers.append((kind, callback))

    def post(self, message: Message) -> None:
        for kind, callback in self._subscribers:
            if isinstance(message, kind):
                callback(message)
