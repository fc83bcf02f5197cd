"""Where a run reads its video from and writes it to: a :class:`Location`.

A location is a regular file, standard input or output (``-``, ``pipe:``), a pipe (a FIFO,
``/dev/stdin``, a process substitution: any path that is not a regular file), a URL FFmpeg's
protocols open (``udp://``, ``rtp://``, ``rtsp://``, ``srt://``, ``tcp://``, ``http(s)://``,
...; ``file:`` names a file), a capture device (a path with a demuxer named, as ``ffmpeg -f
v4l2 -i /dev/video0``) or an open binary stream (the Python API). A URL is never resolved as a
path. Only a regular file can be read twice; everything else is read once, as it arrives.
"""

from __future__ import annotations

import dataclasses
import os
import re
import stat
import sys
from dataclasses import dataclass, field
from pathlib import Path

from .errors import MediaError

#: A URL's scheme (``udp:``, ``pipe:``, ``file:``): what FFmpeg's protocols take. One letter
#: before the colon is not a scheme (a drive letter).
_SCHEME = re.compile(r"[A-Za-z][A-Za-z0-9+.-]+:")
_STANDARD = ("-", "pipe:", "pipe:0", "pipe:1")

#: Protocols that send at the sender's pace (UDP underneath, or a live feed by design).
REALTIME = ("udp", "rtp", "rtsp", "srt", "rtmp")

FILE, STANDARD, PIPE, URL, DEVICE, STREAM = ("file", "standard", "pipe", "url", "device",
                                             "stream")


@dataclass(frozen=True)
class Location:
    """One input or output. ``text`` is what the user gave (how messages name it); ``kind`` is
    one of ``file``, ``standard`` (standard input or output), ``pipe``, ``url``, ``device``
    or ``stream`` (an open binary stream, ``handle``); ``format`` the demuxer or muxer asked
    for (None: FFmpeg's choice by the name or the content); ``options`` the demuxer's or
    muxer's options (``rtsp_transport=tcp``); ``live``: read as it comes even if it is a file
    (``--live``: a file still being written, a recording to stop with Ctrl-C)."""

    text: str
    kind: str
    format: str | None = None
    options: dict = field(default_factory=dict, compare=False)
    handle: object = field(default=None, compare=False, repr=False)
    live: bool = False

    @classmethod
    def of(cls, value, format: str | None = None, options: dict | None = None,
           live: bool = False) -> "Location":
        """The location ``value`` names: a :class:`Location` (``format``, ``options`` and
        ``live`` added to its own), a path, a string (``-``, a URL or a path) or an open binary
        stream."""
        options = dict(options or {})
        if isinstance(value, Location):
            return cls(value.text, value.kind, format or value.format,
                       {**value.options, **options}, value.handle, value.live or live)
        if live:
            return dataclasses.replace(cls.of(value, format, options), live=True)
        if hasattr(value, "read") or hasattr(value, "write"):
            return cls(str(getattr(value, "name", "<stream>")), STREAM, format, options, value)
        text = os.fspath(value) if isinstance(value, os.PathLike) else str(value)
        if text in _STANDARD:
            return cls(text, STANDARD, format, options)
        if text.startswith("file:"):
            return cls.of(text[len("file:"):].removeprefix("//"), format, options)
        try:
            mode = os.stat(text).st_mode
        except OSError:  # a URL (what FFmpeg's protocols take), else a file still to be made
            kind = URL if _SCHEME.match(text) and not isinstance(value, Path) else FILE
            return cls(text, kind, format, options)
        if stat.S_ISREG(mode) or stat.S_ISDIR(mode):
            return cls(text, FILE, format, options)
        return cls(text, DEVICE if format and stat.S_ISCHR(mode) else PIPE, format, options)

    @property
    def path(self) -> Path | None:
        """The file system path of a file, a pipe or a device; None for the others."""
        return Path(self.text) if self.kind in (FILE, PIPE, DEVICE) else None

    @property
    def rereadable(self) -> bool:
        """Whether it can be read a second time (a regular file not read ``live``): a run
        that needs the whole clip before rendering reads it twice. What cannot be is live: it
        runs in one pass, each frame encoded a bounded latency after it arrives."""
        return self.kind == FILE and not self.live

    @property
    def realtime(self) -> bool:
        """Whether it sends frames at its own pace, without waiting for the reader: a device or
        a URL of a protocol with no flow control (:data:`REALTIME`). A run that falls behind
        drops its frames rather than keep it waiting (their data would be lost on the way,
        damaged); a pipe, a file read ``live`` or a TCP stream waits for the reader."""
        if self.kind == DEVICE:
            return True
        return self.kind == URL and self.text.split(":", 1)[0].lower() in REALTIME

    @property
    def is_stdout(self) -> bool:
        """Whether writing it writes this process's standard output (``-``, ``pipe:``,
        ``/dev/stdout`` or the file stdout is redirected to): where nothing else may go."""
        if self.kind == STANDARD:
            return True
        if self.path is None:
            return False
        try:
            return os.path.samestat(os.stat(self.path), os.fstat(sys.stdout.fileno()))
        except (OSError, ValueError, AttributeError):  # no such file yet, or no stdout
            return False

    def opened(self, mode: str):
        """What ``av.open`` takes for it: the name, or the stream (standard input or output,
        or the given one)."""
        if self.kind == STREAM:
            return self.handle
        if self.kind == STANDARD:
            return (sys.stdin if mode == "r" else sys.stdout).buffer
        return self.text

    def __fspath__(self) -> str:
        if self.path is None:
            raise TypeError(f"{self.text} is a {self.kind}, not a file system path")
        return self.text

    def __str__(self) -> str:
        return self.text


def check_readable(location: Location) -> None:
    """An input that cannot be read is refused before anything is opened: a missing, empty or
    directory file, or standard input left on a terminal. Streams and URLs are found out when
    they are opened (one line naming them)."""
    if location.kind == STANDARD:
        if sys.stdin is None or sys.stdin.isatty():
            raise MediaError(f"{location}: standard input is a terminal; pipe a video into it "
                             "(cat clip.mp4 | stabflow run -i - ...)")
        return
    if location.kind != FILE:
        return
    path = location.path
    if not path.exists():
        raise MediaError(f"{path}: no such file")
    if path.is_dir():
        raise MediaError(f"{path}: is a directory, not a video file")
    if path.stat().st_size == 0:
        raise MediaError(f"{path}: is empty")
