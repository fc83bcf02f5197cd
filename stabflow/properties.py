"""Typed stage properties: declared once, they validate YAML, parse ``--set`` values and feed docs.

A :class:`Property` is GStreamer's ``GParamSpec`` in miniature: a name, a type, a default, an
optional range or set of choices and a line of documentation.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Any

import yaml

from .errors import ConfigError

_TYPE_NAMES = {bool: "bool", int: "int", float: "float", str: "str", dict: "mapping", list: "list"}


@dataclass(frozen=True)
class Property:
    """One typed, documented setting of a stage (or of the pipeline's ``analysis`` section).

    ``minimum``/``maximum`` are inclusive unless ``exclusive_minimum`` is set; ``nullable`` allows
    ``null`` (meaning "automatic", e.g. "match the source").
    """

    name: str
    type: type
    default: Any
    doc: str
    minimum: float | None = None
    maximum: float | None = None
    exclusive_minimum: bool = False
    choices: tuple = ()
    nullable: bool = False

    @property
    def type_name(self) -> str:
        name = _TYPE_NAMES.get(self.type, self.type.__name__)
        return f"{name} or null" if self.nullable else name

    @property
    def range_text(self) -> str:
        if self.choices:
            return "one of " + ", ".join(str(c) for c in self.choices)
        low = high = ""
        if self.minimum is not None:
            low = f"> {self.minimum}" if self.exclusive_minimum else f">= {self.minimum}"
        if self.maximum is not None:
            high = f"<= {self.maximum}"
        return " and ".join(part for part in (low, high) if part)

    def validate(self, value: Any, path: str) -> Any:
        """Return ``value`` checked and normalised (ints accepted for floats), or raise ConfigError."""
        if value is None:
            if self.nullable:
                return None
            raise ConfigError(path, f"must be {self.type_name}, got null")
        value = self._coerce(value, path)
        if self.choices and value not in self.choices:
            raise ConfigError(path, f"must be {self.range_text}, got {value!r}")
        if self.minimum is not None:
            too_low = value <= self.minimum if self.exclusive_minimum else value < self.minimum
            if too_low:
                sign = ">" if self.exclusive_minimum else ">="
                raise ConfigError(path, f"must be {sign} {self.minimum:g}, got {value:g}")
        if self.maximum is not None and value > self.maximum:
            raise ConfigError(path, f"must be <= {self.maximum:g}, got {value:g}")
        return value

    def _coerce(self, value: Any, path: str) -> Any:
        kind = self.type
        if kind is float and isinstance(value, int) and not isinstance(value, bool):
            return float(value)
        if kind is float and isinstance(value, float) and not math.isfinite(value):
            raise ConfigError(path, f"must be a finite number, got {value}")
        if kind in (int, float) and isinstance(value, bool):
            raise ConfigError(path, f"must be {self.type_name}, got {value!r}")
        if not isinstance(value, kind):
            raise ConfigError(path, f"must be {self.type_name}, got {_describe(value)}")
        if kind is dict:
            return {str(k): v for k, v in value.items()}
        return value

    def describe(self) -> dict:
        """A JSON-ready description, used by ``stabflow inspect --json`` and the docs."""
        return {
            "name": self.name,
            "type": self.type_name,
            "default": self.default,
            "range": self.range_text or None,
            "doc": self.doc,
        }


class YamlLoader(yaml.SafeLoader):
    """SafeLoader with YAML 1.2 booleans: only true/false, so ``border: off`` stays a string."""


YamlLoader.yaml_implicit_resolvers = {
    first: [(tag, regexp) for tag, regexp in resolvers if tag != "tag:yaml.org,2002:bool"]
    for first, resolvers in yaml.SafeLoader.yaml_implicit_resolvers.items()
}
YamlLoader.add_implicit_resolver(
    "tag:yaml.org,2002:bool", re.compile(r"^(?:true|True|TRUE|false|False|FALSE)$"), list("tTfF")
)


def parse_cli_value(text: str) -> Any:
    """Parse a ``--set key=value`` value as YAML would (``1`` is an int, ``[a, b]`` a list)."""
    try:
        return yaml.load(text, Loader=YamlLoader)
    except yaml.YAMLError:
        return text


def _describe(value: Any) -> str:
    return f"{_TYPE_NAMES.get(type(value), type(value).__name__)} {value!r}"


def validate_properties(
    declared: tuple[Property, ...], given: dict, path: str, owner: str
) -> dict:
    """Check ``given`` against ``declared`` and return every property with defaults filled in."""
    from .suggest import did_you_mean

    by_name = {prop.name: prop for prop in declared}
    values = {prop.name: prop.default for prop in declared}
    for key, value in given.items():
        if key not in by_name:
            hint = did_you_mean(key, by_name)
            raise ConfigError(f"{path}.{key}", f"unknown property of {owner}{hint}")
        values[key] = by_name[key].validate(value, f"{path}.{key}")
    return values
