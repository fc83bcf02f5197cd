"""Which files a batch takes: files as given, a folder's videos, a glob's matches."""

from __future__ import annotations

import glob
import os
from pathlib import Path
from typing import Sequence

from ..errors import UsageError

#: Containers a folder is searched for (case-insensitive); files named explicitly or matched by
#: a glob are taken whatever their suffix.
VIDEO_SUFFIXES = frozenset({".mp4", ".m4v", ".mov", ".mkv", ".webm", ".avi", ".mts", ".m2ts",
                            ".ts", ".mpg", ".mpeg", ".wmv", ".flv", ".3gp", ".mxf", ".y4m"})


def find_inputs(inputs: Sequence[str | os.PathLike], recursive: bool = False,
                skip: Path | None = None) -> list[tuple[Path, Path]]:
    """``(file, root)`` for every input: a file as given (its root: its folder), a folder's
    videos (:data:`VIDEO_SUFFIXES`; its subfolders too with ``recursive``; hidden files never),
    or a glob's files (its root: the folder before the first wildcard; ``**`` with
    ``recursive``). Files under ``skip`` (the output folder) are left out, so outputs inside the
    input tree are never taken for inputs. In order, each file once."""
    found: dict[Path, tuple[Path, Path]] = {}
    skip = skip.resolve() if skip is not None else None
    for item in inputs:
        text = os.fspath(item)
        path = Path(text)
        if path.is_dir():
            pattern = "**/*" if recursive else "*"
            candidates = sorted(p for p in path.glob(pattern) if p.is_file()
                                and p.suffix.lower() in VIDEO_SUFFIXES
                                and not any(part.startswith(".")
                                            for part in p.relative_to(path).parts))
            root = path
        elif path.is_file():
            candidates, root = [path], path.parent
        elif glob.has_magic(text):
            candidates = sorted(Path(p) for p in glob.glob(text, recursive=recursive)
                                if Path(p).is_file())
            root = _glob_root(text)
        else:
            raise UsageError(f"{text}: no such file or folder")
        if not candidates and not path.is_dir():
            raise UsageError(f"{text}: matches no file")
        for candidate in candidates:
            resolved = candidate.resolve()
            if skip is not None and resolved.is_relative_to(skip):
                continue
            found.setdefault(resolved, (candidate, root))
    return list(found.values())


def _glob_root(pattern: str) -> Path:
    """The folder part of a glob before its first wildcard."""
    parts = Path(pattern).parts
    fixed = []
    for part in parts:
        if glob.has_magic(part):
            break
        fixed.append(part)
    return Path(*fixed) if fixed else Path(".")
