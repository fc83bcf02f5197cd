"""How a command talks to its user and how it ends: the progress bar, warnings and notes on
stderr (:class:`Reporter`, subscribed to the pipeline bus), the summary on stdout (stderr when
stdout carries the video), and every failure or signal as one line and an exit code
(:func:`guarded`; a traceback only with ``--debug``)."""

from __future__ import annotations

import json
import shutil
import signal
import sys
import threading

import click

from . import bus as messages
from .config import load_pipeline
from .errors import StabflowError, StopFlag
from .suggest import exception_line, one_line

EXIT_INTERRUPTED = 130
#: Signals that end a command as Ctrl-C does (cleanup runs, one line, exit 128 + the signal).
TERMINATING = tuple(getattr(signal, name) for name in ("SIGTERM", "SIGHUP")
                    if hasattr(signal, name))


def terminal() -> dict:
    """tqdm's ncols and nrows: the terminal's size, 80x24 where it says none (a new
    pseudo-terminal says 0x0, and tqdm would then draw nothing)."""
    size = shutil.get_terminal_size()
    return {"ncols": size.columns, "nrows": size.lines}


class Reporter:
    """Shows a progress bar per phase (tqdm: frames, fps, ETA) and prints warnings, on stderr.
    The bar is drawn only on a terminal (``tty``)."""

    MAX_WARNINGS = 10

    def __init__(self, quiet: bool, video_on_stdout: bool = False):
        self.quiet = quiet
        self.video_on_stdout = video_on_stdout  # -o -: the summary and JSON go to stderr
        self.tty = sys.stderr.isatty()
        self.shown_warnings = 0
        self._bar = None
        self._phase = None

    def load(self, pipeline, overrides, plugins, file_plugins):
        """The pipeline (its notes on stderr unless quiet) and a bus this reporter listens to."""
        from .engine.pipeline import Pipeline

        config = load_pipeline(pipeline, overrides, plugins, file_plugins=file_plugins,
                               note=None if self.quiet else note)
        bus = messages.Bus()
        self.attach(bus)
        return Pipeline(config), bus

    def attach(self, bus: messages.Bus) -> None:
        if self.quiet:
            return
        bus.subscribe(self.progress, messages.Progress)
        bus.subscribe(self.warning, messages.Warning)
        bus.subscribe(lambda message: (self.end_line(), note(message.text)), messages.Note)

    def progress(self, message: messages.Progress) -> None:
        if not self.tty:
            return
        if self._bar is None or self._phase != message.phase:
            from tqdm import tqdm

            self.end_line()
            self._phase = message.phase
            self._bar = tqdm(total=message.total, desc=f"{message.phase:7s}", unit=" frames",
                             file=sys.stderr, mininterval=0.1, **terminal(),
                             bar_format="{desc} {bar} {n_fmt}/{total_fmt} frames{postfix} "
                                        "ETA {remaining}" if message.total else
                                        "{desc} {n_fmt} frames{postfix}")
        latency = f", latency {message.latency_ms:g} ms" if message.latency_ms is not None else ""
        self._bar.set_postfix_str(f"{message.fps:.1f} fps{latency}", refresh=False)
        self._bar.update(message.frame - self._bar.n)

    def warning(self, message: messages.Warning) -> None:
        self.shown_warnings += 1
        if self.shown_warnings > self.MAX_WARNINGS:
            return
        self.end_line()
        more = " (further warnings are counted in the summary)" \
            if self.shown_warnings == self.MAX_WARNINGS else ""
        click.echo(f"warning: {message.text}{more}", err=True)

    def end_line(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None

    def guard(self, work, debug: bool, as_json: bool = False, live: bool = False):
        """``work(stop)``, a run's, under :func:`guarded`, the progress bar closed before
        anything prints. ``live``: a signal ends a live input's recording, which the run
        then finishes and keeps (a success: its summary follows)."""
        result = guarded(work, debug, as_json, self.end_line, stops=True,
                          json_err=self.video_on_stdout, signal_ends=live)
        self.end_line()
        return result

    def summary(self, summary, as_json: bool) -> None:
        """A run's summary on stdout: as JSON, or its one line unless quiet."""
        if as_json:
            click.echo(json.dumps(summary.as_dict(), indent=2), err=self.video_on_stdout)
        elif not self.quiet:
            click.echo(summary.line(), err=self.video_on_stdout)


NOTHING_WRITTEN = "no output written"  # what a stopped command leaves, unless it says


class Terminated(BaseException):
    """The command was ended by SIGINT, SIGTERM or SIGHUP (``finished``: its work was done by
    then; ``left``: what it leaves if not); its exit code is 128 + the signal."""

    def __init__(self, signum: int, finished: bool = False, left: str = NOTHING_WRITTEN):
        super().__init__(signum)
        self.signum, self.finished, self.left = signum, finished, left
        self.exit_code = 128 + signum

    def line(self) -> str:
        name = signal.Signals(self.signum).name
        what = "interrupted" if self.signum == signal.SIGINT else f"terminated ({name})"
        return f"{what} after the command finished" if self.finished else f"{what}; {self.left}"


class Signals:
    """While a command runs, SIGINT (unless ignored, as in a background job), SIGTERM and
    SIGHUP end it. For a command that ``stops`` gracefully (one that runs a pipeline) the first
    only sets ``stop``, which a run honours at its next frame (removing its temporary output),
    and a second raises :class:`Terminated` at once, for a stage stuck between frames; for the
    others the first raises. Later ones are ignored, so the cleanup finishes. A run is not
    interrupted by raising: an exception raised wherever the main thread happens to be can be
    lost or replaced by library code that calls back into Python (numpy's comparison of
    structured arrays in ``np.unique`` turns it into a TypeError). Handlers can only be
    installed from the main thread; elsewhere nothing is installed. ``left``: what a stopped
    command leaves, for its last line."""

    def __init__(self, stops: bool, left: str = NOTHING_WRITTEN):
        self.stop = StopFlag()
        self.left = left
        self.received: list[int] = []
        self._raise_at = 2 if stops else 1  # the signal that raises
        self._previous: dict = {}

    def __enter__(self) -> "Signals":
        if threading.current_thread() is threading.main_thread():
            signums = list(TERMINATING)
            if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
                signums.append(signal.SIGINT)
            self._previous = {signum: signal.signal(signum, self._handle) for signum in signums}
        return self

    def _handle(self, signum, frame) -> None:
        self.received.append(signum)
        if len(self.received) == self._raise_at:
            raise Terminated(self.received[0], left=self.left)
        self.stop.set()

    def __exit__(self, *exc) -> None:
        for signum, old in self._previous.items():
            signal.signal(signum, old)

    def ended(self, finished: bool) -> Terminated | None:
        """What ended the command, if a signal did: whatever the work raised after it
        (Stopped, an error it caused) is reported as the signal."""
        return Terminated(self.received[0], finished, self.left) if self.received else None


def guarded(work, debug: bool, as_json: bool = False, before_failing=None,
             stops: bool = False, left: str = NOTHING_WRITTEN, json_err: bool = False,
             signal_ends: bool = False):
    """Return ``work()`` (with ``stops``: ``work(stop)``, ``stop`` an event the signals set,
    for its runs to honour); any failure of it (Ctrl-C, SIGTERM and SIGHUP included) ends the
    command with one line on stderr (and with ``--json`` a JSON object on stdout) and its exit
    code, after ``before_failing()``; so does a signal received while it ran, even if it
    finished. ``left``: what a command stopped by a signal leaves, for that line;
    ``json_err``: the JSON object goes to stderr (stdout carries the video); ``signal_ends``:
    the first signal only ends the work's input (a live recording), which then finishes as
    usual."""
    with Signals(stops, left) as signals:
        try:
            result = work(signals.stop) if stops else work()
            signalled = signals.ended(finished=True)
            if signalled is not None and not (signal_ends and len(signals.received) == 1):
                raise signalled
            if signalled is not None:
                note(f"{signal.Signals(signals.received[0]).name} ended the live input; "
                      "what came before it was written")
            return result
        except BaseException as error:  # noqa: BLE001 - every failure becomes one line
            if before_failing is not None:
                before_failing()
            signalled = signals.ended(finished=False)
            if signalled is not None and not isinstance(error, Terminated) and not debug:
                error = signalled
            _fail(error, debug, as_json, json_err)


def _failure(error: BaseException) -> tuple[str, int]:
    """What the user is told of ``error`` (for a StabflowError, its own message) and the exit
    code: the error's ``exit_code``, 128 + the signal for a signal, 1 for an internal error."""
    if isinstance(error, KeyboardInterrupt):
        return f"interrupted; {NOTHING_WRITTEN}", EXIT_INTERRUPTED
    if isinstance(error, Terminated):
        return error.line(), error.exit_code
    if isinstance(error, StabflowError):
        return one_line(str(error)), error.exit_code
    return f"internal error: {exception_line(error)} (run with --debug for a traceback)", 1


def _fail(error: BaseException, debug: bool, as_json: bool, json_err: bool = False) -> None:
    """Report ``error`` and exit with its code (``--debug``: re-raise it, for the traceback)."""
    if debug or isinstance(error, SystemExit):
        raise error
    message, code = _failure(error)
    prefix = "error: " if isinstance(error, StabflowError) else ""
    click.echo(f"stabflow: {prefix}{message}", err=True)
    if as_json:
        click.echo(json.dumps({"error": message, "exit_code": code}), err=json_err)
    sys.exit(code)


def note(text: str) -> None:
    """A note from the loader (a plugin file about to run, a stage switched), on stderr."""
    click.echo(f"note: {text}", err=True)
