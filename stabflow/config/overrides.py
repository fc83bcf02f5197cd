"""``--set`` overrides (and the API's ``{key: value}``): parsed, applied to a pipeline's raw mapping
in order, and what a switch of stage keeps; which override an error comes from."""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from ..errors import ConfigError
from ..properties import parse_cli_value
from ..stage import KINDS, StageInfo
from ..suggest import key_text, one_line, shown
from .keys import DEFAULT_STAGES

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


def apply_overrides(raw: dict, overrides: list[Override]) -> tuple[dict, Applied]:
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
    pending (:func:`switched` keeps those the new stage shares and drops the rest), and return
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


def switched(kind: str, info: StageInfo, props: dict, pending: dict[str, str], registry,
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


def culprit(path: str, overrides: list[Override]) -> str | None:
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
