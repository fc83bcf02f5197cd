"""The wording of one-line messages: 'did you mean' hints, and values, keys and exceptions shown
on one line whatever they hold (a YAML key may contain a newline, a value may be huge)."""

import difflib
import re
import reprlib
from collections.abc import Iterable

_PLAIN_KEY = re.compile(r"[\w.+-]+")
_REPR = reprlib.Repr()
_REPR.maxlevel, _REPR.maxlist, _REPR.maxdict = 3, 6, 6
_REPR.maxstring = _REPR.maxother = 80


def did_you_mean(name: str, known: Iterable[str]) -> str:
    """Return ``" (did you mean 'x'?)"`` for the closest known name, or ``""``."""
    close = difflib.get_close_matches(str(name), list(known), n=1, cutoff=0.6)
    return f" (did you mean '{close[0]}'?)" if close else ""


def shown(value) -> str:
    """``repr(value)``, shortened: nested or long values would make a message unreadable."""
    return _REPR.repr(value)


def key_text(key) -> str:
    """A mapping key as a YAML path shows it: a plain name as it is, anything else (a number,
    null, text with spaces or control characters) as its short repr."""
    return key if isinstance(key, str) and _PLAIN_KEY.fullmatch(key) else shown(key)


def one_line(text: str) -> str:
    """``text`` with every run of whitespace, line breaks included, made one space."""
    return " ".join(str(text).split())


def exception_line(error: BaseException) -> str:
    """``Type: message`` on one line; types outside the builtins carry their module
    (``cv2.error``), since their bare name can say little."""
    kind = type(error)
    name = kind.__qualname__ if kind.__module__ == "builtins" else \
        f"{kind.__module__}.{kind.__qualname__}"
    message = one_line(str(error))
    return f"{name}: {message}" if message else name
