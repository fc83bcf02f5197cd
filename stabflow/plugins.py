"""Plugin loading: entry points (group ``stabflow``), modules and ``.py`` files.

A fresh :class:`PluginSet` (one pluggy manager and its registry) is built per pipeline, so tests
and API users never share state through globals.
"""

from __future__ import annotations

import functools
import importlib
import importlib.machinery
import importlib.util
import os
import re
import sys
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType

import pluggy

from . import hookspecs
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
        self._load_entry_points(third_party=os.environ.get(DISABLE_AUTOLOAD, "") in ("", "0"))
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
        loaded: dict[str, str] = {}
        for entry_point in entry_points(group=ENTRY_POINT_GROUP):
            dist = getattr(entry_point, "dist", None)
            if not third_party and (dist is None or dist.name != DISTRIBUTION):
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


@dataclass(frozen=True)
class Distribution:
    """Where an entry point comes from: only the name, all the loader asks of it."""

    name: str  # as its metadata folder spells it


@dataclass(frozen=True)
class EntryPoint:
    """An entry point as ``importlib.metadata.EntryPoint`` has it: ``name``, ``value``
    (``module`` or ``module:attribute``), ``group``, ``dist`` and :meth:`load`."""

    name: str
    value: str
    group: str
    dist: Distribution

    def load(self):
        """The module the value names, or the attribute of it after the colon."""
        reference = self.value.split("[", 1)[0]  # extras ("[name]") play no part in loading
        module, _, attribute = reference.partition(":")
        target = importlib.import_module(module.strip())
        return functools.reduce(getattr, filter(None, attribute.strip().split(".")), target)


def entry_points(group: str) -> list:
    """The entry points of ``group``, found as ``importlib.metadata.entry_points(group=...)``
    finds them (each distribution once: the first of its name on ``sys.path``) but read from the
    ``*.dist-info`` and ``*.egg-info`` folders directly, because importing importlib.metadata
    (it brings in the email package) would cost start-up more than loading the plugins does.
    A path entry that is a zip file or an egg, or another finder of distributions on
    ``sys.meta_path``, is left to importlib.metadata."""
    finders = [finder for finder in sys.meta_path
               if getattr(finder, "find_distributions", None) is not None]
    if any(finder is not importlib.machinery.PathFinder for finder in finders):
        return _metadata_entry_points(group)
    seen: set[str] = set()
    found = []
    for entry in sys.path:
        if not isinstance(entry, str):
            return _metadata_entry_points(group)
        folder = entry or "."
        try:
            children = os.listdir(folder)
        except OSError:
            if os.path.exists(folder):
                return _metadata_entry_points(group)  # a zip file
            continue
        if folder.endswith(".egg"):
            return _metadata_entry_points(group)
        for child in children:
            if not child.lower().endswith((".dist-info", ".egg-info")):
                continue
            name = child.rpartition(".")[0].partition("-")[0]
            key = re.sub(r"[-_.]+", "_", name).lower()
            if key in seen:
                continue  # shadowed by the one found earlier on the path
            seen.add(key)
            found += _read_entry_points(os.path.join(folder, child), group, Distribution(name))
    return found


def _read_entry_points(metadata: str, group: str, dist: Distribution) -> list[EntryPoint]:
    """The ``group`` section of a distribution's ``entry_points.txt`` (none if it has none),
    parsed as importlib.metadata parses it."""
    try:
        with open(os.path.join(metadata, "entry_points.txt"), encoding="utf-8") as handle:
            text = handle.read()
    except (FileNotFoundError, IsADirectoryError, NotADirectoryError, PermissionError):
        return []
    found, section = [], None
    for line in map(str.strip, text.splitlines()):
        if not line or line.startswith("#"):
            continue
        if line.startswith("[") and line.endswith("]"):
            section = line.strip("[]")
        elif section == group:
            name, _, value = line.partition("=")
            found.append(EntryPoint(name.strip(), value.strip(), group, dist))
    return found


def _metadata_entry_points(group: str) -> list:
    from importlib.metadata import entry_points as metadata_entry_points

    return list(metadata_entry_points(group=group))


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
