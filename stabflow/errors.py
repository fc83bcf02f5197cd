"""Errors that reach the user as one line: each names the file, stage, plugin or YAML key at fault."""


class StabflowError(Exception):
    """Base class: ``str(error)`` is the whole one-line message the CLI prints."""

    exit_code = 1


class UsageError(StabflowError):
    """The command or call is incomplete or contradictory (no input given, say)."""

    exit_code = 2


class ConfigError(StabflowError):
    """A pipeline file or override is wrong; the message starts with its YAML path."""

    exit_code = 2

    def __init__(self, path: str, message: str, source: str | None = None):
        super().__init__(message)
        self.path = path
        self.message = message
        self.source = source  # the pipeline file, filled in by the loader when known

    def __str__(self) -> str:
        where = f"{self.source}: " if self.source else ""
        return f"{where}{self.path}: {self.message}" if self.path else f"{where}{self.message}"


class NoEffect(ConfigError):
    """A stage's ``check`` refusing a key that has no effect given others of its stage
    (``because``: their names), e.g. ``stages.smoother.ends: has no effect with tripod: true``.
    The key a user set wins: when the key at fault comes from the pipeline file and an override
    (``--set``, the API's overrides) set one of ``because``, the loader drops the file's key
    with a note and validates again; a key without effect that the user set is refused.
    ``mutual``: the keys of ``because`` have no effect with this one either (two ways of
    setting one thing, such as a bitrate and a constant rate factor), so whichever the user
    set wins."""

    def __init__(self, path: str, message: str, because: tuple[str, ...], mutual: bool = False,
                 source: str | None = None):
        super().__init__(path, message, source)
        self.because = tuple(because)
        self.mutual = mutual


class PluginError(StabflowError):
    """A plugin failed to load, registered badly, or one of its hooks or stages raised."""

    exit_code = 2


class MediaError(StabflowError):
    """The input cannot be read or the output cannot be written."""


class StageError(StabflowError):
    """A stage raised while processing; names the stage and the plugin providing it."""


class Stopped(BaseException):
    """A run ended early because its ``stop`` event was set (by a signal handler, a cancel
    button): raised at the frame after, once its temporary output is removed. Not an
    Exception, as KeyboardInterrupt is not: an ``except Exception`` in a stage or a script
    does not take it for the run failing."""


class StopFlag:
    """A stop for a signal handler to set: ``is_set`` as :class:`threading.Event`'s, ``set``
    without a lock. Event.set takes one, and a second signal arriving in the middle of it would
    run a handler that waits for that lock forever."""

    def __init__(self):
        self._set = False

    def set(self) -> None:
        self._set = True

    def is_set(self) -> bool:
        return self._set


def check_stop(stop) -> None:
    """Raise :class:`Stopped` if ``stop`` (a :class:`threading.Event`, a :class:`StopFlag`,
    or None) is set."""
    if stop is not None and stop.is_set():
        raise Stopped("stopped on request")
