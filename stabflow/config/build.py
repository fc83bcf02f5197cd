"""A pipeline validated and resolved: :class:`PipelineConfig`, built from a raw mapping with its
overrides (:func:`build_config`) or loaded from a file or preset (:func:`load_pipeline`)."""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import ConfigError, NoEffect
from ..locations import STANDARD, URL, Location
from ..plugins import PluginSet, is_file_spec
from ..properties import Property, validate_properties
from ..regions import check_regions, read_mask
from ..stage import KINDS, StageInfo
from ..suggest import did_you_mean, exception_line, key_text, shown
from .keys import ANALYSIS_PROPERTIES, DEFAULT_STAGES, TOP_LEVEL_KEYS
from .overrides import Applied, apply_overrides, culprit, parse_overrides, switched
from .plugin_specs import file_plugins_allowed, resolve_plugin
from .presets import pipeline_file, preset_path
from .reading import load_yaml

@dataclass
class StageConfig:
    info: StageInfo
    props: dict  # every property, defaults filled in
    given: frozenset  # the keys the pipeline set

    def build(self):
        return self.info.cls(**{key: self.props[key] for key in self.given})

    @property
    def who(self) -> str:
        """How messages name the stage: ``features stage 'sift' (plugin 'sift')``."""
        return f"{self.info.kind} stage '{self.info.name}' (plugin '{self.info.plugin}')"


@dataclass
class PipelineConfig:
    """A validated pipeline: every stage resolved to a registered class with full properties."""

    stages: dict[str, StageConfig]
    analysis: dict
    plugins: PluginSet
    input: Path | str | None = None  # str: standard input or output, a URL
    output: Path | str | None = None
    source: str | None = None  # the pipeline file, for error messages
    raw: dict = field(default_factory=dict)
    base_dir: Path | None = None
    extra_plugins: tuple = ()
    file_plugins: bool = True  # whether plugins given as .py files may load

    def settings_digest(self) -> str:
        """A digest of what decides an output besides its input: every stage with all its
        properties, the analysis settings and stabflow's version. Equal settings, equal digest
        (a batch's resume state and a motion file record it). ``analysis.threads`` is left
        out: it is how the analysis is done, and the motion is the same for any number."""
        from .. import __version__

        analysis = {key: value for key, value in self.analysis.items() if key != "threads"}
        described = {"version": __version__, "analysis": analysis,
                     "stages": {kind: [stage.info.name, stage.props]
                                for kind, stage in sorted(self.stages.items())}}
        text = json.dumps(described, sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def with_overrides(self, overrides) -> "PipelineConfig":
        """This pipeline with ``{yaml.path: value}`` or ``["key=value"]`` overrides applied."""
        return build_config(self.raw, self.source, self.base_dir, self.extra_plugins, overrides,
                            file_plugins=self.file_plugins)


def build_config(raw: dict, source: str | None = None, base_dir: Path | None = None,
                 extra_plugins=(), overrides=(), *, file_plugins: bool | None = None,
                 note: Callable[[str], None] | None = None) -> PipelineConfig:
    """Apply ``overrides`` to a raw pipeline mapping, validate it and resolve its stages through
    a fresh plugin set. An error names the override it comes from, else the pipeline file
    ``source``. ``extra_plugins`` (``-p``) are relative to the working directory.
    ``file_plugins=False`` refuses plugins given as files (None: unless
    ``STABFLOW_NO_FILE_PLUGINS=1``); ``note`` is handed each note for the user (a plugin file
    about to run, a stage switched by an override, a key of the file an override made
    meaningless, dropped).

    What an override means: the key it sets wins. A key of the file that it makes meaningless
    (a stage's check raising :class:`~stabflow.errors.NoEffect`) is dropped with a note, but
    one the overrides set themselves is refused. ``null`` unsets a property that is not
    nullable, so its default applies, and is the documented value of one that is (``max_crop:
    null``, no crop window). Switching a stage keeps the properties the two stages share
    (:func:`common_properties`) and drops the others."""
    note = note or (lambda text: None)
    file_plugins = file_plugins_allowed(file_plugins)
    parsed = parse_overrides(overrides)
    extra = tuple(resolve_plugin(spec, Path.cwd(), "-p", file_plugins) for spec in extra_plugins)
    try:
        overridden, applied = apply_overrides(raw, parsed)
        config = _build(overridden, applied, base_dir, extra, file_plugins, note)
    except ConfigError as error:
        error.source = error.source or culprit(error.path, parsed) or source
        raise
    config.source = source
    return config


def _build(raw, applied: Applied, base_dir, extra_plugins, file_plugins, note) -> PipelineConfig:
    for key in raw:
        if key not in TOP_LEVEL_KEYS:
            raise ConfigError(key_text(key), "unknown key" + did_you_mean(key, TOP_LEVEL_KEYS))
    plugin_specs = raw.get("plugins") or []
    if not isinstance(plugin_specs, list) or not all(isinstance(p, str) for p in plugin_specs):
        raise ConfigError("plugins", "must be a list of module names or .py paths")
    here = base_dir or Path.cwd()
    specs = dict.fromkeys([resolve_plugin(spec, here, f"plugins[{index}]", file_plugins)
                           for index, spec in enumerate(plugin_specs)] + list(extra_plugins))
    for spec in filter(is_file_spec, specs):  # each once, though both plugins: and -p name it
        note(f"loading plugin file {spec} (it runs as Python code)")
    plugins = PluginSet(specs)

    analysis = raw.get("analysis") or {}
    if not isinstance(analysis, dict):
        raise ConfigError("analysis", "must be a mapping")
    _unset(analysis, ANALYSIS_PROPERTIES, "analysis", applied)
    analysis = validate_properties(ANALYSIS_PROPERTIES, analysis, "analysis", "analysis")
    check_regions(analysis["exclude"], "analysis.exclude")
    if analysis["exclude_mask"] is not None:
        analysis["exclude_mask"] = str(_path(analysis["exclude_mask"], "analysis.exclude_mask",
                                             base_dir))
        read_mask(analysis["exclude_mask"], "analysis.exclude_mask")

    declared = raw.get("stages") or {}
    if not isinstance(declared, dict):
        raise ConfigError("stages", "must be a mapping of stage kind to stage")
    for kind in declared:
        if kind not in KINDS:
            hint = did_you_mean(kind, KINDS) or f" (kinds: {', '.join(KINDS)})"
            raise ConfigError(f"stages.{key_text(kind)}", "unknown stage kind" + hint)
    stages = {kind: _stage(plugins, kind, declared.get(kind), applied, note) for kind in KINDS}
    _check_path_kind(stages["motion"].info, stages["smoother"].info)
    stages["smoother"] = _fit_path(stages, plugins, declared.get("smoother"), applied, note)

    paths = {key: _path(raw.get(key), key, base_dir) for key in ("input", "output")}
    return PipelineConfig(stages, analysis, plugins, paths["input"], paths["output"], raw=raw,
                          base_dir=base_dir, extra_plugins=extra_plugins,
                          file_plugins=file_plugins)


def _check_path_kind(motion: StageInfo, smoother: StageInfo) -> None:
    """The smoother must smooth every component of the camera path the motion model measures."""
    kind = motion.cls.transform
    refused = smoother.cls.refuses(kind)
    if refused:
        raise ConfigError("stages.smoother", f"smoother stage '{smoother.name}' (plugin "
                          f"'{smoother.plugin}') cannot smooth {', '.join(refused)} of the "
                          f"{kind.kind} path that motion stage '{motion.name}' measures")


def _fit_path(stages: dict, plugins: PluginSet, spec, applied: Applied,
              note: Callable[[str], None]) -> StageConfig:
    """The smoother, once nothing it sets is meaningless on the motion model's kind of path
    (``Smoother.check_path``): a key of the file made so by a motion model an override chose
    is dropped with a note, as :func:`build_config` says; any other is refused."""
    smoother, transform = stages["smoother"], stages["motion"].info.cls.transform
    while True:
        try:
            smoother.info.cls.check_path(smoother.props, transform)
            return smoother
        except NoEffect as error:
            key = error.path.rpartition(".")[2]
            if key not in smoother.given or applied.set_by_user(error.path) or \
                    not applied.touched("stages.motion"):
                raise
            del spec[key]
            note(f"dropped {error.path} from the pipeline: {error.message}")
            smoother = _stage(plugins, "smoother", spec, applied, note)


def _path(value, key: str, base_dir: Path | None) -> Path | None:
    """A path the pipeline gives (``input``, ``output``, ``analysis.exclude_mask``): relative to
    the pipeline file (to ``base_dir``) unless absolute."""
    if value is not None and (not isinstance(value, str) or not value.isprintable()):
        raise ConfigError(key, f"must be a path, got {shown(value)}")
    if not value:
        return None
    if key in ("input", "output") and Location.of(value).kind in (STANDARD, URL):
        return value  # standard input or output, a URL: never a path
    try:
        path = Path(value).expanduser()
    except RuntimeError:  # ~user that does not exist
        raise ConfigError(key, f"cannot expand '{value}': no such user") from None
    return path if path.is_absolute() or base_dir is None else base_dir / path


def _stage(plugins: PluginSet, kind: str, spec, applied: Applied,
           note: Callable[[str], None]) -> StageConfig:
    """The stage of ``kind`` from its entry in the pipeline, ``spec`` (a name, a mapping, or
    None: the kind's default), with the overrides' meaning (:func:`build_config`) applied to
    it; the mapping itself is updated to match (a pipeline's ``raw`` is what it runs)."""
    path = f"stages.{kind}"
    if spec is None:
        spec = DEFAULT_STAGES[kind]
    name_path = path if isinstance(spec, str) else f"{path}.name"
    if isinstance(spec, str):
        spec = {"name": spec}
    if not isinstance(spec, dict):
        raise ConfigError(path, "must be a stage name or a mapping with 'name'")
    name = spec.get("name", DEFAULT_STAGES[kind])
    if not isinstance(name, str) or not name.isprintable():
        raise ConfigError(name_path, f"must be a stage name, got {shown(name)}")
    info = plugins.registry.get(kind, name, name_path)
    if kind in applied.pending:
        switched(kind, info, spec, applied.pending.pop(kind), plugins.registry, note)
    _unset(spec, info.cls.properties, path, applied)
    dropped: dict[str, list[str]] = {}  # why -> the keys dropped for it
    while True:
        props = {key: value for key, value in spec.items() if key != "name"}
        values = validate_properties(info.cls.properties, props, path, f"{kind} stage '{name}'",
                                     info.cls.moved)
        stage = StageConfig(info, values, frozenset(props))
        try:
            _construct(stage, list(props), path)
            break
        except NoEffect as error:
            meaningless = _meaningless(error, path, props, applied)
            if meaningless is None:
                raise
            for key in meaningless:
                del spec[key]
            at_fault = error.path[len(path) + 1:]
            why = error.message if meaningless == [at_fault] else f"{at_fault} {error.message}"
            dropped.setdefault(why, []).extend(map(key_text, meaningless))
    for why, keys in dropped.items():
        listed = f"{', '.join(keys[:-1])} and {keys[-1]}" if len(keys) > 1 else keys[0]
        note(f"dropped {path}.{listed} from the pipeline: {why}")
    return stage


def _meaningless(error: NoEffect, path: str, props: dict, applied: Applied) -> list | None:
    """The keys of the pipeline file to drop for ``error``, raised by the stage at ``path``
    with ``props``: the key at fault when an override set one of its reasons but not the key
    itself; for a mutual error, the reasons the file set when an override set the key at fault.
    None when no override is involved or one set what is at fault: the error stands."""
    key = error.path[len(path) + 1:]

    def user(name: str) -> bool:
        return applied.set_by_user(f"{path}.{name}")

    if key not in props:
        return None
    if not user(key) and any(user(reason) for reason in error.because):
        return [key]
    filed = [reason for reason in error.because if reason in props]
    if error.mutual and user(key) and filed and not any(map(user, filed)):
        return filed
    return None


def _unset(spec: dict, declared: tuple[Property, ...], path: str, applied: Applied) -> None:
    """Remove from ``spec`` each property an override set to null that is not nullable, so its
    default applies (a nullable one keeps null: its documented value)."""
    nullable = {prop.name: prop.nullable for prop in declared}
    for key in [key for key, value in spec.items() if value is None]:
        if key in nullable and not nullable[key] and applied.set_by_user(f"{path}.{key}"):
            del spec[key]


def _construct(stage: StageConfig, keys: list, path: str) -> None:
    """Build the stage once (its ``check`` runs too), so that a constructor refusing its
    settings (OpenCV overflowing, a plugin raising) fails here, naming the key: the first of
    ``keys`` whose addition to the defaults brings the same failure, or the stage itself when
    the defaults alone fail."""
    try:
        stage.build()
    except ConfigError:
        raise
    except Exception as error:
        failure = exception_line(error)
        count = _first_failing(stage, keys, type(error))
        if count == 0:
            raise ConfigError(path, f"{stage.who} fails with its defaults: {failure}") from None
        if count is None:
            raise ConfigError(path, f"{stage.who} refused its settings: {failure}") from None
        raise ConfigError(f"{path}.{keys[count - 1]}", f"{stage.who} refused it: {failure}") \
            from None


def _first_failing(stage: StageConfig, keys: list, failure: type) -> int | None:
    """How many of ``keys``, added in order to the defaults, make the constructor raise
    ``failure``; None if no prefix does (a failure that does not repeat)."""
    for count in range(len(keys) + 1):
        try:
            stage.info.cls(**{key: stage.props[key] for key in keys[:count]})
        except failure:
            return count
        except Exception:  # noqa: BLE001 - another failure of a partial setting: not this one
            continue
    return None


def load_pipeline(pipeline: str | os.PathLike | None = None, overrides=(), extra_plugins=(),
                  *, file_plugins: bool | None = None,
                  note: Callable[[str], None] | None = None) -> PipelineConfig:
    """Load, override and validate a pipeline: a file, a preset's name (:func:`pipeline_file`)
    or, when None, the default preset; the keywords are :func:`build_config`'s."""
    path, preset = (preset_path(), True) if pipeline is None else pipeline_file(pipeline)
    # Relative paths in a user's file are relative to it; in a preset, to here.
    base_dir = Path.cwd() if preset else path.parent.resolve()
    return build_config(load_yaml(path), str(path), base_dir, extra_plugins, overrides,
                        file_plugins=file_plugins, note=note)
