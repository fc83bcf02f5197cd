"""Reading a pipeline file's YAML safely, with errors naming the file, line and column."""

from __future__ import annotations

from pathlib import Path

import yaml

from ..errors import ConfigError
from ..properties import YamlLoader
from ..suggest import one_line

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
