"""Writing files so that nothing is lost: a hidden temporary file beside the target, renamed to
the target's name only when complete, with the mode a new file gets."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from .errors import MediaError


def publish(temporary: Path, target: Path) -> None:
    """Give the finished file the mode a new file gets (mkstemp's is 0600) and its final name."""
    umask = os.umask(0)
    os.umask(umask)
    try:
        os.chmod(temporary, 0o666 & ~umask)
        os.replace(temporary, target)
    except OSError as error:
        raise MediaError(f"{target}: cannot be written or replaced ({error.strerror}); "
                         "nothing was changed") from None


def temporary_path(target: Path) -> Path:
    """A new hidden file beside ``target``, ``.STEM.XXXXXXXX.partial.SUFFIX``: ending like it,
    so a muxer is chosen by its name the same way, and never taken for a finished file."""
    try:
        handle, name = tempfile.mkstemp(prefix=f".{target.stem}.",
                                        suffix=f".partial{target.suffix}", dir=target.parent)
    except OSError as error:
        raise MediaError(f"{target.parent}: cannot write there ({error.strerror})") from None
    os.close(handle)
    return Path(name)


def write_atomically(path: Path, write, newline: str | None = None) -> None:
    """``write(handle)`` into a temporary text file beside ``path``, then :func:`publish` it:
    never half a file, and an existing one stays as it was if writing fails."""
    temporary = temporary_path(path)
    try:
        with open(temporary, "w", newline=newline) as out:
            write(out)
        publish(temporary, path)
    except BaseException:
        temporary.unlink(missing_ok=True)
        raise
