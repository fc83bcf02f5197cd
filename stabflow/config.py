"""Pipeline files: loading, ``--set`` overrides and validation, all before any media is opened.

Every error is a :class:`ConfigError` naming its YAML path, e.g.
``stages.smoother.q_x: must be > 0, got -1``, after the file or the override it comes from.
"""

from __future__ import annotations

import copy
import hashlib
import json
import os
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import yaml

from .errors import ConfigError, NoEffect
from .plugins import PluginSet, is_file_spec, resolve_spec
from .properties import Property, YamlLoader, parse_cli_value, validate_properties
from .regions import check_regions, read_mask
from .stage import KINDS, StageInfo
from .suggest import did_you_mean, exception_line, key_text, one_line, shown

NO_FILE_PLUGINS = "STABFLOW_NO_FILE_PLUGINS"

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
    Property("queue", int, 8, "most frames buffered between the decode, detect, process and "
             "encode threads (fewer where `memory` says)", minimum=1, maximum=256),
    Property("memory", float, 64.0, "MiB of decoded pictures the runner may hold: each queue "
             "between its threads up to an eighth (at least one frame), the smoother's lookahead "
             "up to half; a lookahead needing more makes the run decode the clip twice "
             "(analyse, then render) instead of holding its frames", minimum=0.0,
             exclusive_minimum=True),
    Property("exclude", list, [], "regions never used for motion (a burned-in overlay, a "
             "car's bonnet, landing gear): [x, y, width, height] each, in shares of the frame's "
             "width and height from its top-left corner (0 to 1)"),
    Property("exclude_mask", str, None, "image whose light pixels (above half grey) are never "
             "used for motion, stretched to the frame; relative to the pipeline file",
             nullable=True),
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
    input: Path | None = None
    output: Path | None = None
    source: str | None = None  # the pipeline file, for error messages
    raw: dict = field(default_factory=dict)
    base_dir: Path | None = None
    extra_plugins: tuple = ()
    file_plugins: bool = True  # whether plugins given as .py files may load

    def settings_digest(self) -> str:
        """A digest of what decides an output besides its input: every stage with all its
        properties, the analysis settings and stabflow's version. Equal settings, equal digest
        (a batch's resume state and a motion file record it)."""
        from . import __version__

        described = {"version": __version__, "analysis": self.analysis,
                     "stages": {kind: [stage.info.name, stage.props]
                                for kind, stage in sorted(self.stages.items())}}
        text = json.dumps(described, sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def with_overrides(self, overrides) -> "PipelineConfig":
        """This pipeline with ``{yaml.path: value}`` or ``["key=value"]`` overrides applied."""
        return build_config(self.raw, self.source, self.base_dir, self.extra_plugins, overrides,
                            file_plugins=self.file_plugins)


@dataclass
class Override:
    """One override: the YAML path it sets, its value, and how messages name it (as typed,
    ``--set smoother.q_x=-1``, or ``override smoother.q_x=-1`` for the API's mappings)."""

    parts: list[str]
    value: Any
    text: str

    @property
    def key(self) -> str:
        return ".".join(self.parts)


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


def load_yaml(path: Path) -> dict:
    """Read a pipeline file; errors name the file, and the line and column where known."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError("", "no such pipeline file" if not path.exists() else "not a file",
                          str(path))
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise ConfigError("", "not a text file", str(path)) from None
    except OSError as error:
        raise ConfigError("", f"cannot read it ({error.strerror})", str(path)) from None
    try:
        data = yaml.load(text, Loader=YamlLoader)
    except yaml.MarkedYAMLError as error:
        mark = error.problem_mark or error.context_mark
        problem = error.problem or error.context or "syntax error"
        raise _syntax_error(path, mark.line, mark.column, problem) from None
    except yaml.reader.ReaderError as error:  # a control character, say
        line = text.count("\n", 0, error.position)
        column = error.position - (text.rfind("\n", 0, error.position) + 1)
        raise _syntax_error(path, line, column, f"unacceptable character "
                            f"#x{error.character:04x} ({error.reason})") from None
    except ConfigError as error:  # a duplicate key
        error.source = str(path)
        raise
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError("", "a pipeline file must be a mapping of keys", str(path))
    return data


def _syntax_error(path: Path, line: int, column: int, problem: str) -> ConfigError:
    """``line`` and ``column`` count from 0, as YAML's marks do."""
    return ConfigError("", f"YAML syntax error at line {line + 1}, column {column + 1}: "
                       f"{one_line(problem)}", str(path))


def parse_overrides(overrides: list[str] | dict) -> list[Override]:
    """``["key.path=value"]`` (``--set``: values parsed as YAML) or ``{key.path: value}`` (the
    API: values as given); a leading stage kind means ``stages.<kind>``."""
    if isinstance(overrides, dict):
        return [Override(_key_parts(key, f"override {key}"), value,
                         f"override {key}={shown(value)}") for key, value in overrides.items()]
    return [_parse_set(text) for text in overrides]


def _parse_set(text: str) -> Override:
    label = f"--set {one_line(text)}"
    key, sep, value = text.partition("=")
    if not sep or not key.strip():
        raise ConfigError("", "expected KEY=VALUE", label)
    parts = _key_parts(key.strip(), label)
    try:
        return Override(parts, parse_cli_value(value), label)
    except ConfigError as error:  # a duplicate key in the value
        inner = error.path if error.path[:1] in ("", "[") else f".{error.path}"
        raise ConfigError(".".join(parts) + inner, error.message, label) from None


def _key_parts(key: str, label: str) -> list[str]:
    parts = key.split(".")
    if not all(parts):
        raise ConfigError("", f"'{one_line(key)}' is not a key path (names joined by single "
                          "dots, e.g. smoother.q_x)", label)
    return ["stages", *parts] if parts[0] in KINDS else parts


@dataclass
class Applied:
    """The overrides of a load as applied: the keys each set (a switch of stage sets only the
    stage's name), and per stage kind the properties a switch left pending, each with the name
    of the stage it was set for; which to keep is decided once the stage classes are known."""

    keys: list[str] = field(default_factory=list)
    pending: dict[str, dict[str, str]] = field(default_factory=dict)

    def set_by_user(self, path: str) -> bool:
        """Whether an override set the key at YAML ``path`` (or a mapping holding it)."""
        return any(_within(path, key) for key in self.keys)

    def touched(self, path: str) -> bool:
        """Whether an override set the key at YAML ``path``, a key inside it or a mapping
        holding it."""
        return any(_within(path, key) or _within(key, path) for key in self.keys)


def _apply_overrides(raw: dict, overrides: list[Override]) -> tuple[dict, Applied]:
    """``raw`` with the overrides applied in order; each error names its override."""
    raw = copy.deepcopy(raw)
    applied = Applied()
    for override in overrides:
        try:
            key = _switch_stage(raw, override.parts, override.value, applied.pending)
            if key is None:
                _set_path(raw, override.parts, override.value)
                key = override.key
        except ConfigError as error:
            error.source = override.text
            raise
        for kind, pending in applied.pending.items():  # set for the stage it now names
            for prop in [prop for prop in pending if _within(f"stages.{kind}.{prop}", key)]:
                del pending[prop]
        applied.keys.append(key)
    return raw, applied


def _switch_stage(raw: dict, parts: list[str], value: Any,
                  pending: dict[str, dict[str, str]]) -> str | None:
    """``smoother=NAME`` or ``smoother.name=NAME`` (``.name=null``: the kind's default stage)
    naming another stage than the pipeline's: rename it, keeping the properties set so far as
    pending (:func:`_switched` keeps those the new stage shares and drops the rest), and return
    the key it sets (the stage's name); None for an override that does not switch a stage."""
    if not (len(parts) in (2, 3) and parts[0] == "stages" and parts[1] in KINDS
            and parts[2:] in ([], ["name"])):
        return None
    if value is None and parts[2:] == ["name"]:
        value = DEFAULT_STAGES[parts[1]]
    stages = raw.get("stages")
    old = stages.get(parts[1]) if isinstance(stages, dict) else None
    if not isinstance(value, str) or not isinstance(old, dict):
        return None  # a mapping replacing the stage, or no properties to keep
    kind = parts[1]
    old_name = old.get("name", DEFAULT_STAGES[kind])
    if old_name == value:
        return f"stages.{kind}.name"
    waiting = pending.setdefault(kind, {})
    for prop in old:
        if prop != "name":
            waiting.setdefault(prop, old_name)
    old["name"] = value
    return f"stages.{kind}.name"


def _switched(kind: str, info: StageInfo, props: dict, pending: dict[str, str], registry,
              note: Callable[[str], None]) -> None:
    """Of ``props``, drop those a switch of stage left ``pending`` that the new stage
    ``info`` does not share with the stage they were set for (:func:`common_properties`),
    with a note naming what it kept and what it dropped."""
    kept, dropped, owners = [], [], []
    for prop in [prop for prop in props if prop in pending]:
        owner = pending[prop]
        owners += [owner] if owner not in owners else []
        try:
            shared = common_properties(registry.get(kind, owner, ""), info)
        except ConfigError:  # the old stage is unknown: nothing of it is known to be shared
            shared = frozenset()
        if prop in shared:
            kept.append(key_text(prop))
        else:
            dropped.append(key_text(prop))
            del props[prop]
    if not owners:
        return
    text = f"stages.{kind} switched from {' and '.join(map(key_text, owners))} to " \
           f"{key_text(info.name)}"
    if dropped:
        text += f"; dropped {', '.join(dropped)}"
    if kept:
        text += f"; kept {', '.join(kept)} (shared by both)"
    note(text)


def common_properties(old: StageInfo, new: StageInfo) -> frozenset[str]:
    """The properties a switch from stage ``old`` to ``new`` keeps: those a base class of both
    implements the same way for all its subclasses (its ``common``, e.g. PathSmoother's
    max_crop), which ``new`` still declares; every property when they are the same stage."""
    declared = {prop.name for prop in new.cls.properties}
    if old.cls is new.cls:
        return frozenset(declared)
    bases = [base for base in old.cls.__mro__ if base in new.cls.__mro__]
    return frozenset(name for base in bases for name in vars(base).get("common", ())
                     if name in declared)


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


def _culprit(path: str, overrides: list[Override]) -> str | None:
    """The override an error at YAML ``path`` comes from: the last that set that key, a key
    inside it or a mapping holding it; None when no override touched it (the file is at fault)."""
    if not path:
        return None
    for override in reversed(overrides):
        if _within(path, override.key) or _within(override.key, path):
            return override.text
    return None


def _within(path: str, key: str) -> bool:
    return path == key or path.startswith((f"{key}.", f"{key}["))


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
        overridden, applied = _apply_overrides(raw, parsed)
        config = _build(overridden, applied, base_dir, extra, file_plugins, note)
    except ConfigError as error:
        error.source = error.source or _culprit(error.path, parsed) or source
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


def file_plugins_allowed(file_plugins: bool | None = None) -> bool:
    """``file_plugins`` itself, or when None, whether STABFLOW_NO_FILE_PLUGINS leaves them on."""
    if file_plugins is None:
        return os.environ.get(NO_FILE_PLUGINS, "") in ("", "0")
    return file_plugins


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


def _path(value, key: str, base_dir: Path | None) -> Path | None:
    """A path the pipeline gives (``input``, ``output``, ``analysis.exclude_mask``): relative to
    the pipeline file (to ``base_dir``) unless absolute."""
    if value is not None and (not isinstance(value, str) or not value.isprintable()):
        raise ConfigError(key, f"must be a path, got {shown(value)}")
    if not value:
        return None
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
        _switched(kind, info, spec, applied.pending.pop(kind), plugins.registry, note)
    _unset(spec, info.cls.properties, path, applied)
    dropped: dict[str, list[str]] = {}  # why -> the keys dropped for it
    while True:
        props = {key: value for key, value in spec.items() if key != "name"}
        values = validate_properties(info.cls.properties, props, path, f"{kind} stage '{name}'")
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
