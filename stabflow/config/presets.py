"""The built-in presets (``stabflow/pipelines/NAME.yaml``) and how a command's PIPELINE argument
names a file or a preset."""

from __future__ import annotations

import os
from importlib import resources
from pathlib import Path

from ..errors import ConfigError
from ..suggest import did_you_mean

def preset_path(name: str = "default") -> Path:
    """The pipeline file of a built-in preset (``stabflow/pipelines/NAME.yaml``; ``default`` is what
    ``stabflow run`` uses without a pipeline)."""
    return Path(str(resources.files("stabflow.pipelines") / f"{name}.yaml"))


def presets() -> dict[str, str | None]:
    """Every built-in preset by name, with when to use it: the text its file's first line, a
    comment, starts with up to a colon (``# Walking or running with the camera: ...``), or
    None for a file not starting with a comment."""
    found = {}
    for entry in sorted(resources.files("stabflow.pipelines").iterdir(), key=lambda e: e.name):
        if entry.name.endswith(".yaml"):
            first = (entry.read_text(encoding="utf-8").splitlines() or [""])[0]
            found[entry.name[:-len(".yaml")]] = \
                first.lstrip("#").strip().split(": ")[0] if first.startswith("#") else None
    return found


def pipeline_file(pipeline: str | os.PathLike) -> tuple[Path, bool]:
    """The file of ``pipeline`` as the commands and :func:`load_pipeline` take it, and whether
    it is a preset's: an existing file wins, else a preset's name (``walking``) names the
    preset's file. A bare name that is neither is a ConfigError listing the presets; any other
    path that is not a file (a folder, a name with a suffix) is left to :func:`load_yaml`."""
    path = Path(pipeline)
    text = os.fspath(pipeline)
    known = presets()
    if path.is_file():
        return path, False
    if text in known:
        return preset_path(text), True
    if path.exists() or path.suffix or len(path.parts) != 1:
        return path, False
    raise ConfigError("", f"no such pipeline file or preset{did_you_mean(text, known)}; "
                      f"presets: {', '.join(known)}", text)
