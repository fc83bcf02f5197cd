"""Writing files so that nothing is lost: a hidden temporary file beside the target, renamed to
the target's name only when complete, with the mode a new file gets.

The temporary file is ``.STEM.XXXXXXXX.partial.SUFFIX`` (``XXXXXXXX`` random): it ends like the
target so that a muxer chosen by the suffix is the same. Its name is longer than the target's;
where that would pass the file system's limit, the stem is cut and marked with a digest of the
target's name (``.STE~1a2b3c4d.XXXXXXXX.partial.SUFFIX``), so that every name the file system
takes can be written and the leftovers of one target are never another's.
"""

from __future__ import annotations

import hashlib
import os
import re
import tempfile
from pathlib import Path

from .errors import MediaError

_RANDOM = r"[a-z0-9_]{8}"  # what mkstemp puts between the prefix and the suffix
# The temporary files made here and not yet published or discarded, to the target each is for:
# the sink writes the temporary file and names the target in its messages.
_TARGETS: dict[Path, Path] = {}


def check_name(path: Path) -> None:
    """Refuse a path the file system cannot name (a name over its limit, 255 bytes on most, or a
    whole path over its limit) with one line, before anything is opened: the operating system's
    error would come later and name no file."""
    name_max, path_max = _limits(path.parent)
    if len(os.fsencode(path.name)) > name_max or len(os.fsencode(str(path))) >= path_max:
        raise MediaError(f"{path}: file name too long (the file system takes names of up to "
                         f"{name_max} bytes, paths of up to {path_max - 1})")


def temporary_path(target: Path) -> Path:
    """A new empty hidden file beside ``target``, for writing it (see the module's docstring)."""
    try:
        handle, name = tempfile.mkstemp(prefix=_prefix(target), suffix=_suffix(target),
                                        dir=target.parent)
    except OSError as error:
        raise MediaError(f"{target.parent}: cannot write there ({error.strerror})") from None
    os.close(handle)
    _TARGETS[Path(name)] = target
    return Path(name)


def target_of(path: Path) -> Path:
    """The file ``path`` is written for, to name it in messages: the target of a temporary file
    made by :func:`temporary_path`, else ``path`` itself."""
    return _TARGETS.get(path, path)


def partials_of(target: Path) -> list[Path]:
    """The temporary files of ``target`` still there: what a run stopped from outside (a killed
    worker) leaves."""
    prefix, suffix = _prefix(target), _suffix(target)
    pattern = re.compile(re.escape(prefix) + _RANDOM + re.escape(suffix))
    try:
        return [path for path in target.parent.iterdir() if pattern.fullmatch(path.name)]
    except FileNotFoundError:
        return []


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
    _TARGETS.pop(temporary, None)


def discard(temporary: Path) -> None:
    """Remove an unfinished temporary file: the target stays as it was."""
    temporary.unlink(missing_ok=True)
    _TARGETS.pop(temporary, None)


def write_atomically(path: Path, write, newline: str | None = None) -> None:
    """``write(handle)`` into a temporary text file beside ``path``, then :func:`publish` it:
    never half a file, and an existing one stays as it was if writing fails."""
    check_name(path)
    temporary = temporary_path(path)
    try:
        with open(temporary, "w", newline=newline) as out:
            write(out)
        publish(temporary, path)
    except BaseException:
        discard(temporary)
        raise


def _suffix(target: Path) -> str:
    return f".partial{target.suffix}"


def _prefix(target: Path) -> str:
    """``.STEM.``, its stem cut to fit the temporary name within the file system's limits."""
    name_max, path_max = _limits(target.parent)
    room = min(name_max, path_max - 1 - len(os.fsencode(os.path.join(target.parent, ""))))
    room -= len(os.fsencode(_suffix(target))) + 8 + 2  # the random part and the two dots
    stem = target.stem
    if len(os.fsencode(stem)) <= room:
        return f".{stem}."
    mark = "~" + hashlib.sha1(os.fsencode(target.name)).hexdigest()[:8]
    room -= len(mark)
    if room < 1:
        raise MediaError(f"{target}: file name too long for a temporary file beside it "
                         f"(its suffix '{target.suffix}' leaves no room)")
    while len(os.fsencode(stem)) > room:
        stem = stem[:-1]
    return f".{stem}{mark}."


def _limits(directory: Path) -> tuple[int, int]:
    """The longest name (bytes) the file system of ``directory`` takes and its path limit
    (bytes, with the terminating NUL); Linux's usual 255 and 4096 where it cannot say (a missing
    directory)."""
    try:
        return os.pathconf(directory, "PC_NAME_MAX"), os.pathconf(directory, "PC_PATH_MAX")
    except OSError:
        return 255, 4096
