"""Plugin loading: entry points (group ``stabflow``), modules and ``.py`` files.

A fresh :class:`PluginSet` (one pluggy manager and its registry) is built per pipeline, so tests
and API users never share state through globals.
"""

from __future__ import annotations

import importlib
import importlib.metadata
import importlib.util
import os
import sys
from pathlib import Path
from types import ModuleType

import pluggy

from . import hookspecs
from .environment import env_flag
from .errors import PluginError, StabflowError
from .registry import StageRegistry

ENTRY_POINT_GROUP = "stabflow"
DISABLE_AUTOLOAD = "STABFLOW_DISABLE_PLUGIN_AUTOLOAD"
DISTRIBUTION = "stabflow"  # whose entry points are the built-in stages, loaded whatever the switch


class PluginSet:
    """A plugin manager with its plugins loaded and their stages registered.

    Hooks are called through pluggy (``manager.hook.NAME(...)``), so call order, ``tryfirst``,
    ``trylast``, ``wrapper=True`` and ``firstresult`` behave as pluggy documents. An exception
    from a hook implementation is re-raised as a :class:`PluginError` naming its plugin.
    """

    def __init__(self, extra=()):
        self.manager = pluggy.PluginManager("stabflow")
        self.manager.add_hookspecs(hookspecs)
        self._load_entry_points(third_party=not env_flag(DISABLE_AUTOLOAD))
        for spec in extra:
            self.add(spec)
        self.registry = StageRegistry(self._calling_plugin)
        self.call("stabflow_register_stages", registry=self.registry)
        for spec in extra:
            self._check_contributes(spec)

    def add(self, spec: str) -> None:
        """Load a plugin given as a module name or a path to a ``.py`` file."""
        if self.manager.get_plugin(spec) is not None:
            return  # named twice: loaded once
        module = _import_plugin(spec)
        if self.manager.is_registered(module):
            return
        self._register(module, spec)
        if not self.manager.get_hookcallers(module):
            self.manager.unregister(module)
            raise PluginError(f"plugin '{spec}': implements no stabflow hook (mark functions "
                              "with @stabflow.hookimpl; the hooks are in stabflow/hookspecs.py)")

    def _check_contributes(self, name: str) -> None:
        """A plugin whose only hook is the registration must register something (a plugin
        file whose hook forgot ``registry.register`` would otherwise be silently useless)."""
        plugin = self.manager.get_plugin(name)
        hooks = {caller.name for caller in self.manager.get_hookcallers(plugin) or ()}
        provides = any(info.plugin == name for infos in self.registry.by_kind().values()
                       for info in infos)
        if hooks == {"stabflow_register_stages"} and not provides:
            raise PluginError(f"plugin '{name}': stabflow_register_stages registered no stage")

    def call(self, hook_name: str, **kwargs):
        """Call a hook through pluggy; an implementation's exception names its plugin."""
        hook = getattr(self.manager.hook, hook_name)
        try:
            return hook(**kwargs)
        except StabflowError:
            raise
        except Exception as error:
            plugin = _plugin_in_traceback(error.__traceback__, hook) or "<unknown>"
            raise PluginError(f"plugin '{plugin}': {hook_name} raised "
                              f"{type(error).__name__}: {error}") from error

    def _register(self, plugin, name: str) -> None:
        try:
            self.manager.register(plugin, name=name)
            self.manager.check_pending()  # a hookimpl whose name no hookspec has: a typo
        except (ValueError, pluggy.PluginValidationError) as error:
            if self.manager.is_registered(plugin):
                self.manager.unregister(plugin)
            raise PluginError(f"plugin '{name}': {error}") from error

    def _load_entry_points(self, third_party: bool) -> None:
        """The entry points of group ``stabflow``: the built-in stages (stabflow's own, or
        where stabflow is not installed, :func:`_builtin_entry_points`) and, with
        ``third_party``, every other distribution's."""
        loaded: dict[str, str] = {}
        found = [(entry, _distribution(entry) == DISTRIBUTION)
                 for entry in entry_points(group=ENTRY_POINT_GROUP)]
        if not any(builtin for _, builtin in found):
            found = [(entry, True) for entry in _builtin_entry_points()] + found
        for entry_point, builtin in found:
            if not (builtin or third_party):
                continue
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
            self._register(plugin, entry_point.name)

    def _calling_plugin(self) -> str:
        """The plugin whose ``stabflow_register_stages`` is on the stack (for the registry)."""
        frame = sys._getframe(1)
        codes = _impl_codes(self.manager.hook.stabflow_register_stages)
        while frame is not None:
            if frame.f_code in codes:
                return codes[frame.f_code]
            frame = frame.f_back
        return "<unknown>"


def entry_points(group: str) -> list:
    """The installed entry points of ``group`` (``importlib.metadata``'s)."""
    return list(importlib.metadata.entry_points(group=group))


def _distribution(entry_point) -> str | None:
    """The name of the distribution declaring ``entry_point`` (None when unknown)."""
    return getattr(getattr(entry_point, "dist", None), "name", None)


def _builtin_entry_points() -> list:
    """The built-in stages as stabflow's own entry points name them, from
    :data:`stabflow_plugins.BUILTINS`: a source checkout that was never installed has no
    metadata to read them from, and loads them all the same."""
    from stabflow_plugins import BUILTINS

    return [importlib.metadata.EntryPoint(name, module, ENTRY_POINT_GROUP)
            for name, module in BUILTINS.items()]


def _impl_codes(hook) -> dict:
    return {getattr(impl.function, "__code__", None): impl.plugin_name
            for impl in hook.get_hookimpls()}


def _plugin_in_traceback(traceback, hook) -> str | None:
    """The plugin of the innermost hook implementation a traceback passes through."""
    codes, found = _impl_codes(hook), None
    while traceback is not None:
        found = codes.get(traceback.tb_frame.f_code, found)
        traceback = traceback.tb_next
    return found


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
