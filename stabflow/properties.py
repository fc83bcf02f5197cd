"""Typed stage properties: declared once, they validate YAML, parse ``--set`` values and feed docs.

A :class:`Property` is GStreamer's ``GParamSpec`` in miniature: a name, a type, a default, an
optional range or set of choices and a line of documentation.
"""

from __future__ import annotations

import copy
import math
import re
from dataclasses import dataclass
from typing import Any

import yaml

from .errors import ConfigError
from .suggest import did_you_mean, exception_line, key_text, shown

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

    def __post_init__(self):
        """A default outside the property's own type, range or choices is a bug of the stage
        declaring it: refuse it when the class is defined (a plugin then fails to load, named),
        not when a user first relies on it."""
        try:
            self.validate(self.default, self.name)
        except ConfigError as error:
            raise ValueError(f"property '{self.name}': its default {shown(self.default)} is "
                             f"refused by its own declaration: {error.message}") from None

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
            raise ConfigError(path, f"must be {self.range_text}, got {shown(value)}")
        if self.minimum is not None:
            too_low = value <= self.minimum if self.exclusive_minimum else value < self.minimum
            if too_low:
                sign = ">" if self.exclusive_minimum else ">="
                raise ConfigError(path, f"must be {sign} {_number(self.minimum)}, "
                                  f"got {_number(value)}")
        if self.maximum is not None and value > self.maximum:
            raise ConfigError(path, f"must be <= {_number(self.maximum)}, "
                              f"got {_number(value)}")
        return value

    def _coerce(self, value: Any, path: str) -> Any:
        kind = self.type
        if kind is float and isinstance(value, int) and not isinstance(value, bool):
            try:
                return float(value)
            except OverflowError:
                raise ConfigError(path, f"is too large for a float: {shown(value)}") from None
        if kind is float and isinstance(value, float) and not math.isfinite(value):
            raise ConfigError(path, f"must be a finite number, got {value}")
        if kind in (int, float) and isinstance(value, bool):
            raise ConfigError(path, f"must be {self.type_name}, got {shown(value)}")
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
    """SafeLoader for pipeline files and ``--set`` values, reading what people write:

    - YAML 1.2 booleans: only true/false, so ``border: off`` stays a string;
    - floats also without a dot or an exponent sign (``1e-9``, ``1e3``, ``-.5``; YAML 1.1 reads
      them as strings), digits grouped by underscores as before (``1_000.0``);
    - a duplicate key in a mapping is an error naming both lines (YAML forbids it; PyYAML would
      keep the last silently);
    - nesting deeper than ``MAX_NESTING`` levels (through aliases too), aliases expanding past
      ``MAX_VALUES`` values and text a constructor cannot read (``2001-13-45``, ``!!int x``) are
      YAML errors with their position, never a crash of the loader.
    """

    MAX_NESTING = 100
    MAX_VALUES = 100_000

    def __init__(self, stream):
        super().__init__(stream)
        self._nesting = 0

    def compose_node(self, parent, index):
        self._nesting += 1
        try:
            if self._nesting > self.MAX_NESTING:
                raise yaml.composer.ComposerError(
                    None, None, f"nested more than {self.MAX_NESTING} levels deep",
                    self.peek_event().start_mark)
            return super().compose_node(parent, index)
        finally:
            self._nesting -= 1

    def construct_document(self, node):
        _check_keys(node, self.MAX_NESTING, self.MAX_VALUES)
        return super().construct_document(node)

    def construct_object(self, node, deep=False):
        try:
            return super().construct_object(node, deep=deep)
        except (yaml.YAMLError, ConfigError):
            raise
        except Exception as error:  # a constructor choking on its text
            raise yaml.constructor.ConstructorError(
                None, None, f"cannot read {shown(node.value)}: {exception_line(error)}",
                node.start_mark) from None


_FLOAT = re.compile(r"""^(?:[-+]?(?:[0-9][0-9_]*\.[0-9_]*|\.[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)?
    |[-+]?[0-9][0-9_]*[eE][-+]?[0-9]+
    |[-+]?[0-9][0-9_]*(?::[0-5]?[0-9])+\.[0-9_]*
    |[-+]?\.(?:inf|Inf|INF)
    |\.(?:nan|NaN|NAN))$""", re.VERBOSE)

YamlLoader.yaml_implicit_resolvers = {
    first: [(tag, regexp) for tag, regexp in resolvers
            if tag not in ("tag:yaml.org,2002:bool", "tag:yaml.org,2002:float")]
    for first, resolvers in yaml.SafeLoader.yaml_implicit_resolvers.items()
}
YamlLoader.add_implicit_resolver(
    "tag:yaml.org,2002:bool", re.compile(r"^(?:true|True|TRUE|false|False|FALSE)$"), list("tTfF")
)
YamlLoader.add_implicit_resolver("tag:yaml.org,2002:float", _FLOAT, list("-+0123456789."))


def _check_keys(root: yaml.Node, nesting: int, limit: int) -> None:
    """Walk the composed document as it will be constructed, aliases expanded: refuse a
    duplicate key, naming the mapping's YAML path and both positions; refuse aliases nesting
    deeper than ``nesting`` (an alias inside its own anchor does at once) or expanding past
    ``limit`` values, at the position of the value where that happens."""
    stack = [(root, "", 0)]
    visited = 0
    while stack:
        node, path, depth = stack.pop()
        visited += 1
        if depth > nesting or visited > limit:
            problem = (f"nested more than {nesting} levels deep through aliases"
                       if depth > nesting else f"aliases expand to more than {limit} values")
            raise yaml.composer.ComposerError(None, None, problem, node.start_mark)
        if isinstance(node, yaml.SequenceNode):
            stack += reversed([(child, f"{path}[{i}]", depth + 1)
                               for i, child in enumerate(node.value)])
        elif isinstance(node, yaml.MappingNode):
            first: dict = {}
            children = []
            for key, value in node.value:
                name = key.value if isinstance(key, yaml.ScalarNode) else "?"
                seen = first.setdefault((key.tag, name), key.start_mark)
                if seen is not key.start_mark:
                    raise ConfigError(path, f"duplicate key {shown(name)} "
                                            f"({_positions(seen, key.start_mark)})")
                name = key_text(name)
                children.append((value, f"{path}.{name}" if path else name, depth + 1))
            stack += reversed(children)


def _positions(first: yaml.Mark, second: yaml.Mark) -> str:
    if first.line != second.line:
        return f"lines {first.line + 1} and {second.line + 1}"
    return f"line {first.line + 1}, columns {first.column + 1} and {second.column + 1}"


def parse_cli_value(text: str) -> Any:
    """Parse a ``--set key=value`` value as YAML would (``1`` is an int, ``[a, b]`` a list);
    text YAML cannot parse is taken as a string. A duplicate key is still an error."""
    try:
        return yaml.load(text, Loader=YamlLoader)
    except yaml.YAMLError:
        return text


def _describe(value: Any) -> str:
    return f"{_TYPE_NAMES.get(type(value), type(value).__name__)} {shown(value)}"


def _number(value) -> str:
    """A bound or value in a range message: floats as ``%g``, ints whole (however large)."""
    return f"{value:g}" if isinstance(value, float) else shown(value)


def validate_properties(
    declared: tuple[Property, ...], given: dict, path: str, owner: str,
    moved: dict[str, str] | None = None
) -> dict:
    """Check ``given`` against ``declared`` and return every property with defaults filled in
    (copies of them: a default list or mapping must not be shared between stages). ``moved``:
    keys no longer declared, with where what they did is set now."""
    by_name = {prop.name: prop for prop in declared}
    values = {prop.name: copy.deepcopy(prop.default) for prop in declared}
    for key, value in given.items():
        if key not in by_name:
            hint = f" (now {moved[key]})" if moved and key in moved else \
                did_you_mean(key, by_name)
            raise ConfigError(f"{path}.{key_text(key)}", f"unknown property of {owner}{hint}")
        values[key] = by_name[key].validate(value, f"{path}.{key}")
    return values
