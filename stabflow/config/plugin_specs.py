"""The plugins a pipeline names (``plugins:``, ``-p``): resolved, and refused as files when file
plugins are off (``--no-file-plugins``, ``STABFLOW_NO_FILE_PLUGINS``)."""

from __future__ import annotations

import os
import sys
from pathlib import Path

from ..environment import env_flag
from ..errors import ConfigError
from ..plugins import is_file_spec, resolve_spec
from ..suggest import shown

NO_FILE_PLUGINS = "STABFLOW_NO_FILE_PLUGINS"


def file_plugins_allowed(file_plugins: bool | None = None) -> bool:
    """``file_plugins`` itself, or when None, whether STABFLOW_NO_FILE_PLUGINS leaves them on."""
    return not env_flag(NO_FILE_PLUGINS) if file_plugins is None else file_plugins


def resolve_plugin(spec: str | os.PathLike, base_dir: Path, key: str, file_plugins: bool) -> str:
    """A plugin spec, a file's path made absolute against ``base_dir``; a ConfigError at
    ``key`` (``plugins[i]`` or ``-p``) for a file when file plugins are off."""
    spec = os.fspath(spec)
    if not spec or not spec.isprintable():
        raise ConfigError(key, f"not a module name or .py path: {shown(spec)}")
    if not file_plugins and (is_file_spec(spec) or _found_only_here(spec)):
        raise ConfigError(key, f"refused '{spec}': plugin files are off (--no-file-plugins or "
                          f"{NO_FILE_PLUGINS}=1), since a .py file runs as Python code")
    try:
        return resolve_spec(spec, base_dir)
    except RuntimeError:  # ~user that does not exist
        raise ConfigError(key, f"cannot expand '{spec}': no such user") from None


def _found_only_here(module: str) -> bool:
    """Whether module ``module`` would be imported from the working directory (on sys.path as
    '' with ``python -m``): a file plugin by another name."""
    from importlib.machinery import PathFinder

    here = {"", ".", os.getcwd()}
    installed = [entry for entry in sys.path if entry not in here]
    top = module.split(".")[0]
    # Besides sys.path, the finders of sys.meta_path (an editable install's) import modules.
    elsewhere = any(finder.find_spec(top, installed if finder is PathFinder else None)
                    for finder in sys.meta_path if hasattr(finder, "find_spec"))
    return not elsewhere and PathFinder.find_spec(top, [os.getcwd()]) is not None
