"""Plugin loading: entry points (group ``stabflow``), modules and ``.py`` files.

A fresh :class:`PluginSet` (one pluggy manager and its registry) is built per pipeline, so tests
and API users never share state through globals.
"""

from __future__ import annotations

import importlib
import importlib.util
import os
import sys
from pathlib import Path
from types import ModuleType

import pluggy

from . import hookspecs
from .errors import PluginError, StabflowError
from .registry import StageRegistry

ENTRY_POINT_GROUP = "stabflow"
DISABLE_AUTOLOAD = "STABFLOW_DISABLE_PLUGIN_AUTOLOAD"


class PluginSet:
    """A plugin manager with its plugins loaded and their stages registered."""

    def __init__(self, extra=()):
        self.manager = pluggy.PluginManager("stabflow")
        self.manager.add_hookspecs(hookspecs)
        if os.environ.get(DISABLE_AUTOLOAD, "") in ("", "0"):
            self._load_entry_points()
        for spec in extra:
            self.add(spec)
        self.registry = StageRegistry()
        self._register_stages()

    def add(self, spec: str) -> None:
        """Load a plugin given as a module name or a path to a ``.py`` file."""
        module = _import_plugin(spec)
        name = spec
        if self.manager.is_registered(module):
            return
        try:
            self.manager.register(module, name=name)
        except ValueError as error:
            raise PluginError(f"plugin '{name}': {error}") from error
        except pluggy.PluginValidationError as error:
            raise PluginError(f"plugin '{name}': {error}") from error

    def _load_entry_points(self) -> None:
        from importlib.metadata import entry_points

        loaded: dict[str, str] = {}
        for entry_point in entry_points(group=ENTRY_POINT_GROUP):
            if entry_point.name in loaded:
                if loaded[entry_point.name] == entry_point.value:
                    continue  # the same distribution seen twice (e.g. a stale egg-info)
                raise PluginError(
                    f"plugin '{entry_point.name}' is declared twice: {loaded[entry_point.name]} "
                    f"and {entry_point.value}")
            loaded[entry_point.name] = entry_point.value
            try:
                plugin = entry_point.load()
            except Exception as error:
                raise PluginError(
                    f"plugin '{entry_point.name}' ({entry_point.value}) failed to import: "
                    f"{type(error).__name__}: {error}"
                ) from error
            try:
                self.manager.register(plugin, name=entry_point.name)
            except (ValueError, pluggy.PluginValidationError) as error:
                raise PluginError(f"plugin '{entry_point.name}': {error}") from error

    def _register_stages(self) -> None:
        # Call each plugin's hook on its own so registrations and errors are attributed to it.
        for impl in self.manager.hook.stabflow_register_stages.get_hookimpls():
            self.registry.current_plugin = impl.plugin_name
            try:
                impl.function(**{arg: self.registry for arg in impl.argnames})
            except StabflowError:
                raise
            except Exception as error:
                raise PluginError(
                    f"plugin '{impl.plugin_name}': stabflow_register_stages raised "
                    f"{type(error).__name__}: {error}"
                ) from error
        self.registry.current_plugin = "<unknown>"

    def notify(self, hook_name: str, **kwargs) -> None:
        """Call a notification hook, attributing any exception to the plugin that raised it."""
        for impl in getattr(self.manager.hook, hook_name).get_hookimpls():
            try:
                impl.function(**{arg: kwargs[arg] for arg in impl.argnames})
            except Exception as error:
                raise PluginError(
                    f"plugin '{impl.plugin_name}': {hook_name} raised "
                    f"{type(error).__name__}: {error}"
                ) from error


def is_file_spec(spec: str) -> bool:
    """A plugin named by path (``./x.py``) rather than by module name (``package.module``)."""
    return spec.endswith(".py") or os.sep in spec or "/" in spec


def resolve_spec(spec: str, base_dir: Path) -> str:
    """A file plugin's path made absolute against ``base_dir``; module names unchanged."""
    if not is_file_spec(spec):
        return spec
    path = Path(spec).expanduser()
    return str(path if path.is_absolute() else base_dir / path)


def _import_plugin(spec: str) -> ModuleType:
    if is_file_spec(spec):
        path = Path(spec).expanduser()
        if not path.is_file():
            raise PluginError(f"plugin '{spec}': no such file {path}")
        module_name = f"stabflow_plugin_{path.stem}_{abs(hash(str(path.resolve())))}"
        module_spec = importlib.util.spec_from_file_location(module_name, path)
        module = importlib.util.module_from_spec(module_spec)
        sys.modules[module_name] = module
        try:
            module_spec.loader.exec_module(module)
        except Exception as error:
            del sys.modules[module_name]
            raise PluginError(
                f"plugin '{spec}' failed to import: {type(error).__name__}: {error}"
            ) from error
        return module
    try:
        return importlib.import_module(spec)
    except Exception as error:
        raise PluginError(f"plugin '{spec}' failed to import: {type(error).__name__}: {error}") from error
