"""The ``stabflow`` command. It subscribes to the pipeline bus for progress and warnings; errors
are one line and a non-zero exit code (a traceback only with ``--debug``)."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import click

from . import __version__
from . import bus as messages
from .config import ANALYSIS_PROPERTIES, TOP_LEVEL_KEYS, load_pipeline
from .errors import ConfigError, PluginError, StabflowError
from .plugins import PluginSet, resolve_spec
from .stage import KIND_TITLES

EXIT_INTERRUPTED = 130


class _Reporter:
    """Draws the progress line (frames, fps, ETA) and prints warnings, on stderr."""

    MAX_WARNINGS = 10

    def __init__(self, quiet: bool):
        self.quiet = quiet
        self.tty = sys.stderr.isatty()
        self.last_draw = 0.0
        self.line_open = False
        self.shown_warnings = 0

    def attach(self, bus: messages.Bus) -> None:
        if self.quiet:
            return
        bus.subscribe(self.progress, messages.Progress)
        bus.subscribe(self.warning, messages.Warning)

    def progress(self, message: messages.Progress) -> None:
        now = time.monotonic()
        last = message.total is not None and message.frame >= message.total
        if not self.tty or (now - self.last_draw < 0.1 and not last):
            return
        self.last_draw = now
        total = message.total
        if total:
            done = min(message.frame / total, 1.0)
            bar = "#" * int(done * 24)
            eta = (total - message.frame) / message.fps if message.fps else 0
            text = (f"{message.phase:7s} [{bar:<24s}] {message.frame}/{total} frames "
                    f"{message.fps:5.1f} fps ETA {int(eta) // 60}:{int(eta) % 60:02d}")
        else:
            text = f"{message.phase:7s} {message.frame} frames {message.fps:5.1f} fps"
        click.echo("\r" + text + "\x1b[K", nl=False, err=True)
        self.line_open = True

    def warning(self, message: messages.Warning) -> None:
        self.shown_warnings += 1
        if self.shown_warnings > self.MAX_WARNINGS:
            return
        self.end_line()
        more = " (further warnings are counted in the summary)" \
            if self.shown_warnings == self.MAX_WARNINGS else ""
        click.echo(f"warning: {message.text}{more}", err=True)

    def end_line(self) -> None:
        if self.line_open:
            click.echo(err=True)
            self.line_open = False


def _fail(error: BaseException, debug: bool) -> None:
    if debug:
        raise error
    if isinstance(error, KeyboardInterrupt):
        click.echo("stabflow: interrupted; no output written", err=True)
        sys.exit(EXIT_INTERRUPTED)
    if isinstance(error, StabflowError):
        click.echo(f"stabflow: error: {error}", err=True)
        sys.exit(2 if isinstance(error, (ConfigError, PluginError)) else 1)
    click.echo(f"stabflow: internal error: {type(error).__name__}: {error} "
               "(run with --debug for a traceback)", err=True)
    sys.exit(1)


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="stabflow")
def main() -> None:
    """Stabilize shaky video with swappable, plugin-provided stages."""


_plugin_option = click.option("-p", "--plugin", "plugins", multiple=True, metavar="PLUGIN",
                              help="Load a plugin module or .py file (repeatable).")
_set_option = click.option("--set", "overrides", multiple=True, metavar="KEY=VALUE",
                           help="Override a pipeline key, e.g. smoother.q_x=0.5 or "
                                "sink.crf=20 (repeatable).")
_debug_option = click.option("--debug", is_flag=True, help="Show tracebacks.")


@main.command()
@click.argument("pipeline", required=False, type=click.Path(dir_okay=False, path_type=Path))
@click.option("-i", "--input", "input_path", type=click.Path(path_type=Path),
              help="Input video (overrides the pipeline's input).")
@click.option("-o", "--output", "output_path", type=click.Path(path_type=Path),
              help="Output video (overrides the pipeline's output).")
@_set_option
@_plugin_option
@click.option("--overwrite", is_flag=True, help="Replace an existing output file.")
@click.option("-q", "--quiet", is_flag=True, help="No progress bar or warnings.")
@click.option("--json", "as_json", is_flag=True, help="Print the summary as JSON.")
@_debug_option
def run(pipeline, input_path, output_path, overrides, plugins, overwrite, quiet, as_json, debug):
    """Run PIPELINE (default: the built-in default pipeline) on a video."""
    from .runner import Pipeline

    reporter = _Reporter(quiet)
    try:
        stabilizer = Pipeline(load_pipeline(pipeline, overrides, plugins))
        bus = messages.Bus()
        reporter.attach(bus)
        summary = stabilizer.run(input_path, output_path, overwrite=overwrite, bus=bus)
    except BaseException as error:  # noqa: BLE001 - every failure becomes one line
        reporter.end_line()
        if isinstance(error, SystemExit):
            raise
        _fail(error, debug)
        return
    reporter.end_line()
    if as_json:
        click.echo(json.dumps(summary.as_dict(), indent=2))
    elif not quiet:
        click.echo(summary.line())


@main.command()
@click.argument("pipeline", type=click.Path(dir_okay=False, path_type=Path))
@_set_option
@_plugin_option
@_debug_option
def validate(pipeline, overrides, plugins, debug):
    """Check PIPELINE without opening any media."""
    try:
        config = load_pipeline(pipeline, overrides, plugins)
    except BaseException as error:  # noqa: BLE001 - Ctrl-C too: one line, exit 130
        _fail(error, debug)
        return
    chain = ", ".join(f"{kind}={stage.info.name}" for kind, stage in config.stages.items())
    click.echo(f"{pipeline}: ok ({chain})")


@main.command()
@click.argument("name", required=False)
@click.option("--json", "as_json", is_flag=True, help="Machine-readable output.")
@click.option("--markdown", is_flag=True, help="The stage reference as Markdown (docs).")
@_plugin_option
@_debug_option
def inspect(name, as_json, markdown, plugins, debug):
    """List every stage by kind, or describe stage NAME."""
    try:
        registry = PluginSet([resolve_spec(p, Path.cwd()) for p in plugins]).registry
        if name is None:
            _list_stages(registry, as_json, markdown)
            return
        found = registry.find(name)
        if not found:
            from .suggest import did_you_mean

            raise StabflowError(f"no stage named '{name}'{did_you_mean(name, registry.names())}")
        if as_json:
            described = [info.describe() for info in found]
            click.echo(json.dumps(described[0] if len(described) == 1 else described, indent=2))
            return
        for info in found:
            click.echo(_describe_stage(info))
    except BaseException as error:  # noqa: BLE001
        _fail(error, debug)


def _list_stages(registry, as_json: bool, markdown: bool) -> None:
    by_kind = registry.by_kind()
    if as_json:
        click.echo(json.dumps({kind: [info.describe() for info in infos]
                               for kind, infos in by_kind.items()}, indent=2))
        return
    if markdown:
        click.echo(reference_markdown(by_kind))
        return
    for kind, infos in by_kind.items():
        click.echo(f"{KIND_TITLES[kind]} (stages.{kind}):")
        for info in infos:
            click.echo(f"  {info.name:14s} {info.cls.description}  [plugin: {info.plugin}]")


def _describe_stage(info) -> str:
    cls = info.cls
    lines = [f"{cls.name} ({info.kind}, plugin '{info.plugin}')", f"  {cls.description}", "",
             "Properties:"]
    for prop in cls.properties:
        range_text = f", {prop.range_text}" if prop.range_text else ""
        lines.append(f"  {prop.name} ({prop.type_name}, default {prop.default!r}{range_text})")
        lines.append(f"      {prop.doc}")
    if not cls.properties:
        lines.append("  (none)")
    if cls.example:
        lines += ["", "Example:"] + ["  " + line for line in cls.example.splitlines()]
    return "\n".join(lines)


def reference_markdown(by_kind) -> str:
    """The pipeline key and stage reference, generated from the declarations (docs/reference.md)."""
    out = ["# Pipeline reference", "",
           "Generated by `stabflow inspect --markdown` from the stage declarations; do not edit.",
           "", "## Top-level keys", "", "| key | meaning |", "|---|---|"]
    out += [f"| `{key}` | {doc} |" for key, doc in TOP_LEVEL_KEYS.items()]
    out += ["", "## `analysis`", "", "| key | type | default | range | doc |", "|---|---|---|---|---|"]
    out += [_row(prop) for prop in ANALYSIS_PROPERTIES]
    for kind, infos in by_kind.items():
        out += ["", f"## {KIND_TITLES[kind]}: `stages.{kind}`"]
        for info in infos:
            out += ["", f"### `{info.name}` (plugin `{info.plugin}`)", "", info.cls.description, ""]
            if info.cls.properties:
                out += ["| key | type | default | range | doc |", "|---|---|---|---|---|"]
                out += [_row(prop) for prop in info.cls.properties]
            if info.cls.example:
                out += ["", "```yaml", info.cls.example, "```"]
    return "\n".join(out) + "\n"


def _row(prop) -> str:
    return (f"| `{prop.name}` | {prop.type_name} | `{prop.default!r}` | {prop.range_text} | "
            f"{prop.doc} |")
