"""FFmpeg's own words for a failure: the text of an error, and the last error FFmpeg logged
while a block ran (PyAV's exception often says less: "Invalid argument")."""

from __future__ import annotations

import contextlib

import av.logging


def reason(error: Exception) -> str:
    """The error's text as FFmpeg gives it (its strerror), else the exception's."""
    return getattr(error, "strerror", None) or str(error)


@contextlib.contextmanager
def ffmpeg_errors():
    """Run the block with FFmpeg's log passed to PyAV (it drops it unless its logging is on) and
    held back from Python's logging; yields a function giving the text of the last error FFmpeg
    logged in the block, or of the exception raised, to say why an encoder refused."""
    quiet = av.logging.get_level() is None
    if quiet:
        av.logging.set_level(av.logging.ERROR)
    errors_before = av.logging.get_last_error()[0]

    def logged(error: Exception) -> str:
        count, last = av.logging.get_last_error()
        return last[2].strip() if count > errors_before and last[2].strip() else reason(error)

    try:
        with av.logging.Capture():
            yield logged
    finally:
        if quiet:
            av.logging.set_level(None)
