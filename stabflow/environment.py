"""The environment variables stabflow reads, and how a switch among them is read."""

from __future__ import annotations

import os

from .errors import UsageError

TRUE, FALSE = ("1", "true", "yes", "on"), ("", "0", "false", "no", "off")


def env_flag(name: str) -> bool:
    """Whether the switch ``name`` is on: 1, true, yes or on (any case); unset, empty, 0,
    false, no or off leave it off; any other value is refused, naming the variable."""
    value = os.environ.get(name, "").strip().lower()
    if value in TRUE:
        return True
    if value in FALSE:
        return False
    raise UsageError(f"{name}={os.environ[name]!r}: expected 1, true, yes or on (or 0, false, "
                     "no, off, empty)")
