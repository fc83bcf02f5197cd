"""The ``stabflow`` commands: their arguments and options and what each calls. How a command
talks to the user (progress, warnings and notes from the bus) and how it ends (one line and an
exit code for a failure or a signal) is :mod:`stabflow.console`'s."""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

import click

from . import __version__
from . import bus as messages
from .batching import DEFAULT_TEMPLATE, EXECUTORS, REPORT_NAME
from .config import (ANALYSIS_PROPERTIES, TOP_LEVEL_KEYS, file_plugins_allowed, load_pipeline,
                     presets, resolve_plugin)
from .console import Reporter, guarded, note, terminal
from .errors import UsageError
from .locations import Location
from .plugins import PluginSet
from .stage import KIND_TITLES
from .suggest import did_you_mean

@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="stabflow")
def main() -> None:
    """Stabilize shaky video with swappable, plugin-provided stages.

    Errors are one line on stderr. Exit codes: 0 done; 1 media or run-time error (or an
    internal error); 2 pipeline, plugin or usage error, found before any media is opened;
    130 after Ctrl-C, 143 after SIGTERM, 129 after SIGHUP (the partial output is removed).
    """


_plugin_option = click.option("-p", "--plugin", "plugins", multiple=True, metavar="PLUGIN",
                              help="Load a plugin module or .py file (repeatable).")
_no_file_plugins_option = click.option(
    "--no-file-plugins", "file_plugins", is_flag=True, flag_value=False, default=None,
    help="Refuse plugins given as .py files (in plugins: or -p): they run as Python code. "
         "STABFLOW_NO_FILE_PLUGINS=1 does the same.")
_set_option = click.option(
    "--set", "overrides", multiple=True, metavar="KEY=VALUE",
    help="Override a pipeline key, e.g. smoother.q_x=0.5 or sink.crf=20 (repeatable, applied "
         "in order). The key set wins: keys of the pipeline it makes meaningless are dropped "
         "with a note. KEY=null unsets KEY, so its default applies (a key that takes null "
         "gets null). smoother=NAME or smoother.name=NAME switches the stage, keeping the "
         "properties the two stages share and dropping the others.")
_debug_option = click.option("--debug", is_flag=True, help="Show tracebacks.")
_JSON_ERRORS = 'On failure: {"error": MESSAGE, "exit_code": N}, besides the line on stderr.'


PIPELINE_RULES = ("PIPELINE is a pipeline file or a preset's name (stabflow run --help lists "
                  "them): an existing file wins over a preset of the same name, and a name "
                  "that is neither is an error listing the presets.")


class _TakesPipeline(click.Command):
    """A command taking PIPELINE: its help ends with how PIPELINE is found."""

    def format_help_text(self, ctx, formatter) -> None:
        super().format_help_text(ctx, formatter)
        formatter.write_paragraph()
        with formatter.indentation():
            formatter.write_text(PIPELINE_RULES)


class _ListsPresets(_TakesPipeline):
    """A command taking PIPELINE whose help lists the presets, each with when to use it."""

    def format_epilog(self, ctx, formatter) -> None:
        with formatter.section("Presets"):
            formatter.write_dl([(name, when or "") for name, when in presets().items()])
        super().format_epilog(ctx, formatter)


@main.command(cls=_ListsPresets)
@click.argument("pipeline", required=False, type=click.Path(path_type=Path))
@click.option("-i", "--input", "input_path", metavar="INPUT",
              help="Input video (overrides the pipeline's input): a file, - for standard "
                   "input, a pipe, a URL FFmpeg opens (udp://, rtsp://, srt://, http://, ...) "
                   "or a device (with --input-format). Anything but a file is read once, as "
                   "it comes, in one pass.")
@click.option("--input-format", metavar="DEMUXER",
              help="The input's demuxer, as ffmpeg's -f before -i (v4l2, mpegts, ...).")
@click.option("--input-option", "input_options", multiple=True, metavar="KEY=VALUE",
              help="A demuxer or protocol option, as ffmpeg takes before -i (rtsp_transport="
                   "tcp, timeout=5000000, ...); repeatable.")
@click.option("--live", is_flag=True,
              help="Read the input as it comes, even a file (one still being written, a "
                   "recording to end with Ctrl-C): one pass, as for a stream.")
@click.option("-o", "--output", "output_path", metavar="OUTPUT",
              help="Output video (overrides the pipeline's output): a file, - for standard "
                   "output, a pipe or a URL (udp://, srt://, rtmp://, ...).")
@click.option("--format", "output_format", metavar="MUXER",
              help="The output's container (sets stages.sink.container): what - or a URL "
                   "is written as (mpegts, matroska, flv, ...).")
@_set_option
@_plugin_option
@_no_file_plugins_option
@click.option("--overwrite", is_flag=True, help="Replace an existing output file.")
@click.option("--side-by-side", is_flag=True,
              help="Write the input and the stabilized video next to each other.")
@click.option("-q", "--quiet", is_flag=True, help="No progress bar, warnings or notes.")
@click.option("--json", "as_json", is_flag=True,
              help="Print the summary as JSON. " + _JSON_ERRORS)
@_debug_option
def run(pipeline, input_path, input_format, input_options, live, output_path, output_format,
        overrides, plugins, file_plugins, overwrite, side_by_side, quiet, as_json, debug):
    """Run PIPELINE (default: the preset 'default') on a video."""
    reporter = Reporter(quiet, output_path is not None and Location.of(output_path).is_stdout)
    if output_format:
        overrides = (f"sink.container={output_format}", *overrides)
    source = None
    if input_path is not None or input_format or input_options or live:
        if input_path is None:
            raise click.UsageError("--input-format, --input-option and --live need -i/--input")
        source = Location.of(input_path, input_format, _options(input_options), live)

    def work(stop):
        runnable, bus = reporter.load(pipeline, overrides, plugins, file_plugins)
        return runnable.run(source, output_path, overwrite=overwrite, bus=bus,
                            side_by_side=side_by_side, stop=stop)

    reporter.summary(reporter.guard(work, debug, as_json,
                                    live=source is not None and not source.rereadable), as_json)


def _options(pairs: tuple[str, ...]) -> dict[str, str]:
    """``--input-option`` values (``KEY=VALUE``) as a mapping."""
    options = {}
    for pair in pairs:
        key, equals, value = pair.partition("=")
        if not equals or not key:
            raise click.BadParameter(f"'{pair}': expected KEY=VALUE",
                                     param_hint="'--input-option'")
        options[key] = value
    return options


def _pipeline_and(arguments: tuple, names: str,
                  count: int | None = None) -> tuple[str | None, list[str]]:
    """``[PIPELINE] REST...`` (``count``: how many REST are, when fixed): the first argument
    is the pipeline when it is a YAML file by its suffix, or when nothing of its name exists
    (an existing file or folder is an input) and it is a preset's name, one argument too
    many, or a bare name close to a preset's (the loader then says it is neither)."""
    rest = list(arguments)
    if rest and _is_pipeline(rest[0], count is not None and len(rest) == count + 1):
        pipeline = rest.pop(0)
    else:
        pipeline = None
    if not rest:
        raise click.UsageError(f"missing {names}")
    return pipeline, rest


def _is_pipeline(argument: str, one_too_many: bool) -> bool:
    path = Path(argument)
    if path.suffix.lower() in (".yaml", ".yml"):
        return True
    if path.exists():
        return False
    known = presets()
    bare = not path.suffix and len(path.parts) == 1 and not set(argument) & set("*?[")
    return argument in known or one_too_many or bare and bool(did_you_mean(argument, known))


@main.command(cls=_TakesPipeline)
@click.argument("arguments", nargs=-1, required=True, metavar="[PIPELINE] IN")
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path), required=True,
              help="The motion file to write.")
@click.option("--export", "export", type=click.Choice(["json", "csv"]), default="json",
              show_default=True, help="json: the motion file render reads; csv: a table "
                                      "(per frame: pts, time, status, motion, pose).")
@_set_option
@_plugin_option
@_no_file_plugins_option
@click.option("--overwrite", is_flag=True, help="Replace an existing output file.")
@click.option("-q", "--quiet", is_flag=True, help="No progress bar, warnings or notes.")
@_debug_option
def analyze(arguments, output, export, overrides, plugins, file_plugins, overwrite, quiet,
            debug):
    """Measure IN's camera motion into a motion file, to render later without analysing again.

    Only the analysis stages run (features, clusterer, motion model)."""
    pipeline, rest = _pipeline_and(arguments, "IN", 1)
    if len(rest) != 1:
        raise click.UsageError(f"expected one input, got {len(rest)}")
    reporter = Reporter(quiet)

    def work(stop):
        runnable, bus = reporter.load(pipeline, overrides, plugins, file_plugins)
        motion = runnable.analyze(Path(rest[0]), output if export == "json" else None,
                                  overwrite=overwrite, bus=bus, stop=stop)
        if export == "csv":
            motion.to_csv(output)
        return motion

    motion = reporter.guard(work, debug)
    if not quiet:
        weak = sum(status != "ok" for status in motion.statuses)
        click.echo(f"{len(motion)} frames measured ({weak} weak or cut) -> {output}")


@main.command(cls=_TakesPipeline)
@click.argument("arguments", nargs=-1, required=True, metavar="[PIPELINE] IN MOTION")
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path), required=True,
              help="The stabilized video to write.")
@_set_option
@_plugin_option
@_no_file_plugins_option
@click.option("--overwrite", is_flag=True, help="Replace an existing output file.")
@click.option("-q", "--quiet", is_flag=True, help="No progress bar, warnings or notes.")
@click.option("--json", "as_json", is_flag=True,
              help="Print the summary as JSON. " + _JSON_ERRORS)
@_debug_option
def render(arguments, output, overrides, plugins, file_plugins, overwrite, quiet, as_json,
           debug):
    """Render IN from MOTION (a motion file from analyze, or vid.stab's .trf) with the pipeline's
    smoother and compensator: no analysis."""
    pipeline, rest = _pipeline_and(arguments, "IN and MOTION", 2)
    if len(rest) != 2:
        raise click.UsageError(f"expected IN and MOTION, got {len(rest)} arguments")
    reporter = Reporter(quiet)

    def work(stop):
        runnable, bus = reporter.load(pipeline, overrides, plugins, file_plugins)
        return runnable.render(Path(rest[0]), Path(rest[1]), output, overwrite=overwrite,
                               bus=bus, stop=stop)

    reporter.summary(reporter.guard(work, debug, as_json), as_json)


@main.command(cls=_TakesPipeline)
@click.argument("arguments", nargs=-1, required=True, metavar="[PIPELINE] MOTION")
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path), required=True,
              help="The figure to write (png, svg or pdf, by its suffix).")
@click.option("--video", type=click.Path(dir_okay=False, path_type=Path),
              help="The video MOTION was measured on, for a vid.stab .trf: its frame size and "
                   "rate, which the .trf does not record (a motion file from analyze does).")
@_set_option
@_plugin_option
@_no_file_plugins_option
@_debug_option
def plot(arguments, output, video, overrides, plugins, file_plugins, debug):
    """Plot MOTION's camera path over time, measured and smoothed by the pipeline's smoother
    (x, y, roll), and the crop each frame needs to show no border."""
    from . import motion as motions
    from . import plot as plots
    from .engine.pipeline import Pipeline

    pipeline, rest = _pipeline_and(arguments, "MOTION", 1)
    if len(rest) != 1:
        raise click.UsageError(f"expected one motion file, got {len(rest)}")
    path = Path(rest[0])

    def work():
        vidstab = motions.is_vidstab(path)
        if vidstab and video is None:
            raise UsageError(f"{path}: a vid.stab file does not record the video's size: give "
                             "the video it was measured on (--video IN)")
        if video is not None and not vidstab:
            raise UsageError(f"--video: only a vid.stab .trf needs it ({path} records its "
                             "video's size and rate)")
        config = load_pipeline(pipeline, overrides, plugins, file_plugins=file_plugins,
                               note=note)
        if video is None:
            motion = motions.read(path)
        else:  # the smoother is started with the video's rate, as a render of it would be
            stream = Pipeline(config).probe(video)
            motion = dataclasses.replace(motions.read(path, (stream.width, stream.height)),
                                         fps=stream.fps)
        plots.plot(motion, Pipeline(config), output)

    guarded(work, debug)
    click.echo(f"-> {output}")


@main.command("batch", cls=_TakesPipeline)
@click.argument("arguments", nargs=-1, required=True, metavar="[PIPELINE] INPUTS...")
@click.option("-o", "--output-dir", type=click.Path(file_okay=False, path_type=Path),
              required=True, help="Where the outputs go (created if missing).")
@click.option("-r", "--recursive", is_flag=True,
              help="Search folders' subfolders too (and let ** in globs cross folders).")
@click.option("--name", "template", default=DEFAULT_TEMPLATE, show_default=True,
              help="Output name below the output folder, from {dir} (the input's folder "
                   "below its root), {stem}, {suffix} and {name}, e.g. '{dir}/{stem}.mkv'.")
@_set_option
@_plugin_option
@_no_file_plugins_option
@click.option("-j", "--jobs", type=click.IntRange(min=1),
              help="Files at once (default: the number of cores; with --scheduler, the "
                   "number of the cluster's worker threads).")
@click.option("--resume", is_flag=True,
              help="Skip files whose outputs are complete and up to date for these settings; "
                   "do the others again, replacing their outputs.")
@click.option("--overwrite", is_flag=True,
              help="Replace existing outputs (without it or --resume, a batch with an "
                   "existing output is refused before any file starts).")
@click.option("--dry-run", is_flag=True,
              help="List what would be done (with --resume, what would be skipped too), and "
                   "do nothing.")
@click.option("--executor", type=click.Choice(EXECUTORS), default="local", show_default=True,
              help="local: a process pool; dask: a dask.distributed cluster (pip install "
                   "'stabflow[dask]').")
@click.option("--scheduler", metavar="tcp://HOST:PORT",
              help="With --executor dask: the scheduler of an existing cluster (default: "
                   "start a LocalCluster of --jobs workers).")
@click.option("--metrics", "measure", is_flag=True,
              help="Measure every output against its input (as stabflow metrics) into the "
                   "report.")
@click.option("-q", "--quiet", is_flag=True, help="No progress bar or per-file lines.")
@click.option("--json", "as_json", is_flag=True,
              help="Print the report as JSON. " + _JSON_ERRORS)
@click.option("--json-progress", is_flag=True,
              help="One JSON object per event on stdout (file started, fps, file finished).")
@_debug_option
def batch_command(arguments, output_dir, recursive, template, overrides, plugins, file_plugins,
                  jobs, resume, overwrite, dry_run, executor, scheduler, measure, quiet,
                  as_json, json_progress, debug):
    """Stabilize many videos with one pipeline: files, globs or folders into OUTPUT_DIR.

    A failing file never stops the others; the exit code is 1 if any failed. Every file's
    result goes to OUTPUT_DIR/stabflow-report.json. Outputs that exist already are refused
    (exit 2) unless --overwrite or --resume; an output folder that cannot be written is
    refused before any file starts (exit 1)."""
    from .batching import batch

    pipeline, inputs = _pipeline_and(arguments, "INPUTS: give files, globs or folders")
    display = _BatchDisplay(quiet or as_json, json_progress)

    def work(stop):
        bus = messages.Bus()
        display.attach(bus)
        return batch(inputs, output_dir, pipeline, overrides, plugins, jobs=jobs,
                     recursive=recursive, template=template, resume=resume,
                     overwrite=overwrite, dry_run=dry_run, executor=executor, scheduler=scheduler,
                     file_plugins=file_plugins, metrics=measure, bus=bus, stop=stop)

    kept = f"the files that finished are kept (see {Path(output_dir) / REPORT_NAME})"
    report = guarded(work, debug, as_json, display.close, stops=True, left=kept)
    display.close()
    if as_json:
        click.echo(json.dumps(report.as_dict(), indent=2))
    elif dry_run and not quiet:
        for result in report.files:
            skipped = " (up to date: skipped)" if result.status == "skipped" else ""
            click.echo(f"{result.input} -> {result.output}{skipped}")
    if not quiet and not as_json:
        click.echo(report.line(), err=json_progress)
    if report.failed:
        sys.exit(1)


class _BatchDisplay:
    """What ``stabflow batch`` shows: a tqdm bar of files (with the running files' fps and the
    ETA) and a line per failed file on stderr, or with ``--json-progress`` a JSON object per
    event on stdout."""

    def __init__(self, quiet: bool, json_progress: bool):
        self.quiet, self.json_progress = quiet, json_progress
        self._bar = None

    def attach(self, bus: messages.Bus) -> None:
        from .batching import FileProgress

        if self.json_progress:
            bus.subscribe(self._json, FileProgress)
        elif not self.quiet:
            bus.subscribe(self._draw, FileProgress)

    def _json(self, message) -> None:
        event = {"done": message.done, "total": message.total, "failed": message.failed,
                 "fps": message.current, "eta": message.eta}
        if message.finished is not None:
            event["finished"] = dataclasses.asdict(message.finished)
        click.echo(json.dumps(event))

    def _draw(self, message) -> None:
        from tqdm import tqdm

        if self._bar is None:
            self._bar = tqdm(total=message.total, unit="file", file=sys.stderr,
                             disable=None, **terminal())
        self._bar.n = message.done
        fps = ", ".join(f"{name} {fps:.0f} fps" for name, fps in message.current.items())
        self._bar.set_postfix_str(fps[:60], refresh=False)
        self._bar.refresh()
        finished = message.finished
        if finished is not None and finished.status == "failed":
            text = finished.error if finished.input in finished.error else \
                f"{finished.input}: {finished.error}"
            self._bar.write(f"failed: {text}", file=sys.stderr)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None


@main.command()
@click.argument("source", metavar="IN", type=click.Path(dir_okay=False, path_type=Path))
@click.argument("output", metavar="OUT", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--json", "as_json", is_flag=True,
              help="Print the figures as JSON. " + _JSON_ERRORS)
@_debug_option
def metrics(source, output, as_json, debug):
    """Measure how much shake OUT (a stabilized IN) removed and how much picture it kept.

    ITF, residual jitter, Liu et al.'s stability score, cropping, border and distortion, all
    from a neutral tracker (not stabflow's estimator), so any tool's output can be compared."""
    from . import metrics as measures
    from .errors import MediaError

    def work():
        for path in (source, output):
            if not path.is_file():
                raise MediaError(f"{path}: no such file")
        try:
            return measures.compare(source, output)
        except av.error.FFmpegError as error:
            raise MediaError(f"{getattr(error, 'filename', None) or source}: not a video "
                             f"FFmpeg can read ({error.strerror})") from None

    import av

    figures = guarded(work, debug, as_json)
    if as_json:
        click.echo(json.dumps(figures.as_dict(), indent=2))
    else:
        click.echo("\n".join(figures.lines()))


@main.command(cls=_TakesPipeline)
@click.argument("pipeline", type=click.Path(path_type=Path))
@_set_option
@_plugin_option
@_no_file_plugins_option
@_debug_option
def validate(pipeline, overrides, plugins, file_plugins, debug):
    """Check PIPELINE without opening any media.

    Every stage is constructed once, so settings a constructor refuses are found too."""
    config = guarded(lambda: load_pipeline(pipeline, overrides, plugins,
                                            file_plugins=file_plugins, note=note), debug)
    chain = ", ".join(f"{kind}={stage.info.name}" for kind, stage in config.stages.items())
    click.echo(f"{pipeline}: ok ({chain})")


@main.command()
@click.argument("name", required=False)
@click.option("--json", "as_json", is_flag=True, help="Machine-readable output. " + _JSON_ERRORS)
@click.option("--markdown", is_flag=True, help="The stage reference as Markdown (docs).")
@_plugin_option
@_no_file_plugins_option
@_debug_option
def inspect(name, as_json, markdown, plugins, file_plugins, debug):
    """List every stage by kind, or describe stage NAME."""
    guarded(lambda: _inspect(name, as_json, markdown, plugins, file_plugins), debug, as_json)


def _inspect(name, as_json: bool, markdown: bool, plugins, file_plugins) -> None:
    """The body of ``stabflow inspect``; a name no plugin provides is a UsageError."""
    allowed = file_plugins_allowed(file_plugins)
    registry = PluginSet([resolve_plugin(p, Path.cwd(), "-p", allowed) for p in plugins]).registry
    if name is None:
        _list_stages(registry, as_json, markdown)
        return
    found = registry.find(name)
    if not found:
        raise UsageError(f"no stage named '{name}'{did_you_mean(name, registry.names())}")
    if as_json:
        described = [info.describe() for info in found]
        click.echo(json.dumps(described[0] if len(described) == 1 else described, indent=2))
        return
    for info in found:
        click.echo(_describe_stage(info))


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
    for trait, text in cls.traits().items():
        lines += ["", f"{trait.capitalize()}: {text}"]
    if cls.example:
        lines += ["", "Example:"] + ["  " + line for line in cls.example.splitlines()]
    return "\n".join(lines)


def reference_markdown(by_kind) -> str:
    """The pipeline key and stage reference, generated from the declarations (docs/reference.md)."""
    out = ["# Pipeline reference", "",
           "Generated by `stabflow inspect --markdown` from the stage declarations; do not edit.",
           "", "Any key can be set from the command line with `--set KEY=VALUE` (repeatable, "
           "applied in order; `stages.` may be left out, as in `--set smoother.q_x=0.01`). "
           "The key set wins: a key of the pipeline it makes meaningless (`--set "
           "smoother.tripod=true` on a pipeline setting the smoother's `strength`) is dropped, "
           "and a note on stderr names it; a meaningless key set by `--set` itself is refused. "
           "`--set KEY=null` unsets a key whose type has no null, so its default applies; for "
           "a key that takes null (\"type or null\" below), null is the value its doc gives. "
           "`--set smoother=NAME` or `--set smoother.name=NAME` switches a stage: the "
           "properties both stages share (a `PathSmoother`'s `blend`, `max_shift`, "
           "`max_angle`, `max_crop`, `auto_crop`, `tripod`, `horizon_lock`, `reference`) are "
           "kept, the others dropped, and a note on stderr names both.",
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
            for trait, text in info.cls.traits().items():
                out += ["", f"{trait.capitalize()}: {text}"]
            if info.cls.example:
                out += ["", "```yaml", info.cls.example, "```"]
    return "\n".join(out) + "\n"


def _row(prop) -> str:
    return (f"| `{prop.name}` | {prop.type_name} | `{prop.default!r}` | {prop.range_text} | "
            f"{prop.doc} |")
