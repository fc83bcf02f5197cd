"""The sink on a thread of its own (:class:`Encoder`), behind a bounded queue, so encoding
overlaps the analysis and warping of the frames after it."""

from __future__ import annotations

import dataclasses
import threading

from ..errors import MediaError, StabflowError, Stopped
from ..media import Frame, InputStreams
from ..stage import Stage, call_stage
from .pump import END, Queue, put_until


class Encoder:
    """Feeds ``sink``'s writer for ``temporary`` (a :class:`~stabflow.Location`: a file's
    temporary file, or the output itself; ``target`` in messages) from a queue: frames
    are encoded, other items passed through. ``wide``: the pictures are twice the stream's
    width (side by side). A failure of the writer is raised at the next :meth:`put`; leaving
    the context on an error drops what is queued and closes the output incomplete."""

    def __init__(self, sink: Stage, streams: InputStreams, temporary, target,
                 channel: Queue, wide: bool = False):
        if wide:  # the sink learns the wider picture it will be given
            streams = dataclasses.replace(streams, video=dataclasses.replace(
                streams.video, width=2 * streams.video.width))
        self.sink, self.target = sink, target
        self.writer = call_stage(sink, f"opening {target}", sink.open, temporary, streams)
        self.queue = channel
        self.error: BaseException | None = None
        self.abort = threading.Event()  # a failed run: drop what is queued, encode nothing more
        self.thread = threading.Thread(target=self._work, daemon=True, name="stabflow-encode")
        self.thread.start()

    def put(self, item) -> None:
        put_until(self.queue, item, lambda: self.error is not None)
        if self.error is not None:
            raise self.error

    def _work(self) -> None:
        try:
            while (item := self.queue.get()) is not END:
                if self.abort.is_set():
                    continue
                if isinstance(item, Frame):
                    self.writer.write(item)
                else:
                    self.writer.passthrough(item)
                item = None  # not kept while waiting for the next one
        except BaseException as error:
            self.error = self._failure(error)
            while self.queue.get() is not END:
                pass

    def __enter__(self):
        return self

    def __exit__(self, kind, value, traceback):
        if kind is not None:
            self.abort.set()
        self.queue.put(END)
        self.thread.join()
        complete = kind is None and self.error is None
        try:
            self.writer.close(complete)
        except Exception as error:
            if complete:
                raise self._failure(error) from error
        if kind is None and self.error is not None:
            raise self.error
        return False

    def _failure(self, error: BaseException) -> BaseException:
        if isinstance(error, (StabflowError, KeyboardInterrupt, Stopped)):
            return error
        if isinstance(error, BrokenPipeError):  # -o - | head: the reader left
            return MediaError(f"{self.target}: the reader at the other end closed it (broken "
                              "pipe); stopped writing")
        return MediaError(f"{self.sink} failed writing {self.target}: "
                          f"{type(error).__name__}: {error}")
