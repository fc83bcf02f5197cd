"""Pipeline files: loading, ``--set`` overrides and validation, all before any media is opened.

Every error is a :class:`ConfigError` naming its YAML path, e.g.
``stages.smoother.q_x: must be > 0, got -1``.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import yaml

from .errors import ConfigError
from .plugins import PluginSet, resolve_spec
from .properties import Property, YamlLoader, parse_cli_value, validate_properties
from .stage import KINDS, StageInfo
from .suggest import did_you_mean

DEFAULT_STAGES = {
    "source": "av",
    "features": "sift",
    "clusterer": "fuzzy",
    "motion": "rigid",
    "smoother": "kalman",
    "compensator": "warp",
    "sink": "av",
}

ANALYSIS_PROPERTIES = (
    Property("width", int, 240, "width in pixels of the grey proxy frames motion is measured on "
             "(never upscaled; motion is scaled back to full resolution)", minimum=32),
    Property("queue", int, 8, "frames buffered between the decode, detect, process and encode "
             "threads", minimum=1, maximum=256),
)

TOP_LEVEL_KEYS = {
    "input": "the video to stabilize (relative paths are relative to the pipeline file)",
    "output": "where to write the result (same rule)",
    "plugins": "modules or .py files to load as plugins, besides the installed ones",
    "analysis": "how motion is measured: " + ", ".join(p.name for p in ANALYSIS_PROPERTIES),
    "stages": "the stage of each kind, by name or as {name: ..., property: value}",
}


@dataclass
class StageConfig:
    info: StageInfo
    props: dict  # every property, defaults filled in
    given: frozenset  # the keys the pipeline set

    def build(self):
        return self.info.cls(**{key: self.props[key] for key in self.given})


@dataclass
class PipelineConfig:
    """A validated pipeline: every stage resolved to a registered class with full properties."""

    stages: dict[str, StageConfig]
    analysis: dict
    plugins: PluginSet
    input: Path | None = None
    output: Path | None = None
    source: str | None = None  # the pipeline file, for error messages
    raw: dict = field(default_factory=dict)
    base_dir: Path | None = None
    extra_plugins: tuple = ()

    def with_overrides(self, overrides) -> "PipelineConfig":
        """This pipeline with ``{yaml.path: value}`` or ``["key=value"]`` overrides applied."""
        raw = apply_overrides(self.raw, overrides)
        return build_config(raw, self.source, self.base_dir, self.extra_plugins)


def default_pipeline_path() -> Path:
    return Path(str(resources.files("stabflow_pipelines") / "default.yaml"))


def load_yaml(path: Path) -> dict:
    """Read a pipeline file; errors name the file (and line and column for syntax errors)."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError("", "no such pipeline file" if not path.exists() else "not a file",
                          str(path))
    try:
        data = yaml.load(path.read_text(encoding="utf-8"), Loader=YamlLoader)
    except UnicodeDecodeError:
        raise ConfigError("", "not a text file", str(path)) from None
    except yaml.MarkedYAMLError as error:
        mark = error.problem_mark
        problem = error.problem or error.context or "syntax error"
        raise ConfigError("", f"YAML syntax error at line {mark.line + 1}, column "
                          f"{mark.column + 1}: {problem}", str(path)) from None
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError("", "a pipeline file must be a mapping of keys", str(path))
    return data


def apply_overrides(raw: dict, overrides: list[str] | dict) -> dict:
    """Apply ``key.path=value`` overrides; a leading stage kind means ``stages.<kind>``."""
    raw = copy.deepcopy(raw)
    items = overrides.items() if isinstance(overrides, dict) else [_split(o) for o in overrides]
    for key, value in items:
        parts = key.split(".")
        if parts[0] in KINDS:
            parts.insert(0, "stages")
        if isinstance(value, str) and not isinstance(overrides, dict):
            value = parse_cli_value(value)
        _set_path(raw, parts, value)
    return raw


def _split(override: str) -> tuple[str, str]:
    key, sep, value = override.partition("=")
    if not sep or not key:
        raise ConfigError("--set", f"expected key=value, got '{override}'")
    return key.strip(), value


def _set_path(raw: dict, parts: list[str], value: Any) -> None:
    node = raw
    for depth, part in enumerate(parts[:-1]):
        child = node.get(part)
        if parts[0] == "stages" and depth == 1 and isinstance(child, str):
            child = {"name": child}  # smoother: kalman  +  smoother.q_x=1
        if child is None:
            child = {}
        if not isinstance(child, dict):
            raise ConfigError(".".join(parts[: depth + 1]), "is not a mapping, cannot set "
                              f"'{'.'.join(parts)}'")
        node[part] = child
        node = child
    node[parts[-1]] = value


def build_config(raw: dict, source: str | None = None, base_dir: Path | None = None,
                 extra_plugins=()) -> PipelineConfig:
    """Validate a raw pipeline mapping and resolve its stages through a fresh plugin set."""
    try:
        config = _build(raw, base_dir, tuple(extra_plugins))
        config.source = source
        return config
    except ConfigError as error:
        error.source = error.source or source
        raise


def _build(raw, base_dir, extra_plugins) -> PipelineConfig:
    for key in raw:
        if key not in TOP_LEVEL_KEYS:
            raise ConfigError(str(key), "unknown key" + did_you_mean(key, TOP_LEVEL_KEYS))
    plugin_specs = raw.get("plugins") or []
    if not isinstance(plugin_specs, list) or not all(isinstance(p, str) for p in plugin_specs):
        raise ConfigError("plugins", "must be a list of module names or .py paths")
    here = base_dir or Path.cwd()
    plugins = PluginSet([resolve_spec(spec, here) for spec in plugin_specs] + list(extra_plugins))

    analysis = raw.get("analysis") or {}
    if not isinstance(analysis, dict):
        raise ConfigError("analysis", "must be a mapping")
    analysis = validate_properties(ANALYSIS_PROPERTIES, analysis, "analysis", "analysis")

    declared = raw.get("stages") or {}
    if not isinstance(declared, dict):
        raise ConfigError("stages", "must be a mapping of stage kind to stage")
    for kind in declared:
        if kind not in KINDS:
            hint = did_you_mean(kind, KINDS) or f" (kinds: {', '.join(KINDS)})"
            raise ConfigError(f"stages.{kind}", "unknown stage kind" + hint)
    stages = {kind: _stage(plugins, kind, declared.get(kind)) for kind in KINDS}

    paths = {}
    for key in ("input", "output"):
        value = raw.get(key)
        if value is not None and not isinstance(value, str):
            raise ConfigError(key, f"must be a path, got {value!r}")
        if value:
            path = Path(value).expanduser()
            paths[key] = path if path.is_absolute() or base_dir is None else base_dir / path
    return PipelineConfig(stages, analysis, plugins, paths.get("input"), paths.get("output"),
                          raw=raw, base_dir=base_dir, extra_plugins=extra_plugins)


def _stage(plugins: PluginSet, kind: str, spec) -> StageConfig:
    path = f"stages.{kind}"
    if spec is None:
        spec = DEFAULT_STAGES[kind]
    name_path = path if isinstance(spec, str) else f"{path}.name"
    if isinstance(spec, str):
        spec = {"name": spec}
    if not isinstance(spec, dict):
        raise ConfigError(path, "must be a stage name or a mapping with 'name'")
    props = dict(spec)
    name = props.pop("name", DEFAULT_STAGES[kind])
    if not isinstance(name, str):
        raise ConfigError(name_path, f"must be a stage name, got {name!r}")
    info = plugins.registry.get(kind, name, name_path)
    values = validate_properties(info.cls.properties, props, path, f"{kind} stage '{name}'")
    info.cls.check(values, frozenset(props))
    return StageConfig(info, values, frozenset(props))


def load_pipeline(path: Path | None = None, overrides=(), extra_plugins=()) -> PipelineConfig:
    """Load, override and validate a pipeline file (the default pipeline when ``path`` is None)."""
    # Relative paths in a user's file are relative to it; in the built-in one, to here.
    base_dir = Path(path).parent.resolve() if path is not None else Path.cwd()
    path = Path(path) if path is not None else default_pipeline_path()
    raw = apply_overrides(load_yaml(path), overrides)
    extra = [resolve_spec(spec, Path.cwd()) for spec in extra_plugins]  # -p: relative to here
    return build_config(raw, str(path), base_dir, extra)
