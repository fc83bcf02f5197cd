"""The threads of a run and the bounded queues between them.

Decoding and detection each run on a thread of their own (:class:`Pump`), a queue ahead of the
next step, so both cores work; each queue is bounded in items and in bytes of decoded pictures
(:class:`Queue`), so memory is bounded by the queues, never by the video's length.
"""

from __future__ import annotations

import dataclasses
import queue
import threading
from collections import deque
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

from ..media import Frame, Proxy
from .budget import picture_bytes
from .threads import yield_to_the_encoder

END = object()  # the last item a queue carries


@dataclass
class Detected:
    """A decoded frame with its proxy and what the feature backend detected on it; ``frame`` is
    None in the first pass of a two-pass run, which needs only the proxy."""

    frame: Frame | None
    proxy: Proxy
    features: Any
    pts: int | None = None  # the frame's, kept when the frame is not


def held_bytes(item) -> int:
    """The bytes of decoded pictures a queued item holds: a frame's samples; a detected frame's
    proxy, and its frame's samples when it keeps them; nothing for another item (a passthrough
    packet, compressed)."""
    if isinstance(item, Frame):
        return picture_bytes(item.picture)
    if isinstance(item, Detected):
        frame = picture_bytes(item.frame.picture) if item.frame is not None else 0
        return frame + int(item.proxy.image.nbytes)
    return 0


def put_until(channel, item, stopped: Callable[[], bool]) -> bool:
    """Put ``item`` on ``channel`` (a :class:`Queue` or :class:`queue.Queue`), waiting for room
    a tenth of a second at a time until ``stopped()``; whether it was put."""
    while not stopped():
        try:
            channel.put(item, timeout=0.1)
            return True
        except queue.Full:
            continue
    return False


class Queue:
    """A queue between two threads bounded in items and in bytes of decoded pictures
    (:func:`held_bytes`): ``put`` waits while it holds ``items`` entries or while the new one
    would take it past ``limit`` bytes; an empty queue takes any one item, however large."""

    def __init__(self, items: int, limit: int):
        self.items, self.limit = items, limit
        self.bytes = 0
        self._entries: deque = deque()
        self._changed = threading.Condition()

    def put(self, item, timeout: float | None = None) -> None:
        """Queue ``item``, waiting for room at most ``timeout`` seconds (then queue.Full)."""
        size = held_bytes(item)
        with self._changed:
            if not self._changed.wait_for(lambda: self._room(size), timeout):
                raise queue.Full
            self._entries.append((item, size))
            self.bytes += size
            self._changed.notify_all()

    def _room(self, size: int) -> bool:
        return not self._entries or (len(self._entries) < self.items and
                                     self.bytes + size <= self.limit)

    def get(self):
        with self._changed:
            self._changed.wait_for(lambda: self._entries)
            item, size = self._entries.popleft()
            self.bytes -= size
            self._changed.notify_all()
            return item


class Pump:
    """Iterates ``items`` on a thread of its own, a bounded queue ahead of the consumer;
    ``prepare``, if given, turns each :class:`Frame` into what is queued (other items pass),
    on ``workers`` threads of their own, in order. ``yielding``: the thread runs at a lower
    priority (:func:`~stabflow.engine.threads.yield_to_the_encoder`). ``behind``: a live
    input's pump never waits for room for a frame; a frame that finds the queue full is handed
    to ``behind(frame)`` and dropped, and the frames after it are numbered on without a gap.
    Neither thread keeps an item once it has passed it on."""

    #: Frames each worker has in flight: two, so that none waits for the pump between frames
    #: (a frame handed on while the next is already queued for it).
    in_flight = 2

    def __init__(self, items, channel: Queue, name: str, prepare=None, yielding: bool = False,
                 workers: int = 1, behind: Callable[[Frame], None] | None = None):
        self.queue = channel
        self.behind = behind
        self._numbered = 0  # with behind: frames queued so far
        self.yielding = yielding
        self.workers = workers
        self.stop = threading.Event()
        self.error: BaseException | None = None
        self.prepare = prepare
        self.thread = threading.Thread(target=self._work, args=(items,), daemon=True,
                                       name=f"stabflow-{name}")
        self.thread.start()

    def _work(self, items) -> None:
        if self.yielding:
            yield_to_the_encoder()
        iterator = iter(items)
        pool = ThreadPoolExecutor(self.workers, f"{self.thread.name}-") if self.workers > 1 \
            else None
        ahead: deque[Future] = deque()  # with workers: prepared or being prepared, in order
        try:
            for item in iterator:
                if self.prepare is not None and isinstance(item, Frame):
                    if pool is None:
                        item = self.prepare(item)
                    else:
                        ahead.append(pool.submit(self.prepare, item))
                        item = None
                        if len(ahead) < self.in_flight * self.workers:
                            continue
                        item = ahead.popleft().result()  # the oldest frame, prepared
                elif ahead:  # another stream's item: the frames read before it go first
                    while ahead:
                        if not self._offer(ahead.popleft().result()):
                            return
                if not self._offer(item):
                    return
                item = None  # not kept while the next one is read
            while ahead:
                if not self._offer(ahead.popleft().result()):
                    return
        except BaseException as error:  # handed to the consumer thread
            self.error = error
        finally:
            if pool is not None:
                pool.shutdown(wait=True, cancel_futures=True)
            if hasattr(iterator, "close"):
                iterator.close()  # stops an upstream pump too
        self._offer(END)

    def _offer(self, item) -> bool:
        """Queue ``item`` unless the consumer has stopped listening; say whether it was queued
        (a live input's frame dropped for want of room counts as queued: the pump goes on)."""
        if self.behind is not None and isinstance(item, Frame):
            if item.index != self._numbered:
                item = dataclasses.replace(item, index=self._numbered)
            try:
                self.queue.put(item, timeout=0)
            except queue.Full:
                self.behind(item)
                return not self.stop.is_set()
            self._numbered += 1
            return True
        return put_until(self.queue, item, self.stop.is_set)

    def __iter__(self):
        try:
            while True:
                item = self.queue.get()
                if item is END:
                    break
                yield item
                item = None  # not kept while waiting for the next one
            if self.error is not None:
                raise self.error
        finally:
            self.stop.set()
            self.thread.join()


class Peeked:
    """A reader whose items up to the first frame are read ahead, to learn that frame's size
    before the run takes its shape; iterating gives them again, then the rest."""

    def __init__(self, reader):
        self.streams = reader.streams
        self._items = iter(reader)
        self._head = []
        for item in self._items:
            self._head.append(item)
            if isinstance(item, Frame):
                break

    @property
    def picture(self):
        """The first frame's picture until the items are iterated (None then, or without a
        frame): not kept beyond, so it is not held through the run."""
        return next((item.picture for item in self._head if isinstance(item, Frame)), None)

    def __iter__(self):
        head, self._head = self._head, []
        try:
            yield from head
            del head
            yield from self._items
        finally:
            if hasattr(self._items, "close"):
                self._items.close()
