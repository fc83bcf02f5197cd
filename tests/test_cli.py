"""The command line: inspect, validate, run, version; one-line errors without tracebacks."""

import json

from click.testing import CliRunner

from conftest import EXAMPLES
from stabflow import __version__
from stabflow.cli import main


def invoke(*args):
    return CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False)


def test_version():
    result = invoke("--version")
    assert result.exit_code == 0 and __version__ in result.output


def test_inspect_lists_every_stage_by_kind_with_its_plugin():
    result = invoke("inspect")
    assert result.exit_code == 0
    lines = result.output.splitlines()
    for title, stage in [("Feature backends", "sift"), ("Clusterers", "fuzzy"),
                         ("Motion models", "rigid"), ("Smoothers", "kalman"),
                         ("Compensators", "warp"), ("Sources", "av"), ("Sinks", "av")]:
        heading = next(i for i, line in enumerate(lines) if line.startswith(title))
        assert lines[heading + 1].split()[0] == stage
        assert lines[heading + 1].endswith(f"[plugin: {stage}]")


def test_inspect_a_stage_shows_properties_with_type_default_range_and_doc():
    result = invoke("inspect", "moving-average", "-p", EXAMPLES / "moving_average.py")
    assert result.exit_code == 0
    assert "moving-average (smoother, plugin '" in result.output
    assert "radius (int, default 15, >= 1 and <= 1000)" in result.output
    assert "frames averaged on each side" in result.output
    assert "Example:" in result.output


def test_inspect_json_for_one_stage_and_all():
    one = json.loads(invoke("inspect", "warp", "--json").output)
    assert one["kind"] == "compensator" and one["plugin"] == "warp"
    assert {"name", "type", "default", "range", "doc"} <= set(one["properties"][0])
    everything = json.loads(invoke("inspect", "--json").output)
    assert [s["name"] for s in everything["smoother"]] == ["kalman"]


def test_inspect_unknown_stage_suggests():
    result = invoke("inspect", "kalmann")
    assert result.exit_code == 1
    assert result.output.strip() == "stabflow: error: no stage named 'kalmann' (did you mean 'kalman'?)"


def test_validate_ok_and_error_exit_codes(write_pipeline):
    good = invoke("validate", write_pipeline())
    assert good.exit_code == 0 and ": ok (source=av, features=lk" in good.output
    bad = invoke("validate", write_pipeline(), "--set", "features.step=0")
    assert bad.exit_code == 2
    assert bad.output.strip().endswith("stages.features.step: must be >= 2, got 0")
    assert "Traceback" not in bad.output and len(bad.output.strip().splitlines()) == 1


def test_run_prints_a_one_line_summary(write_pipeline, clip, tmp_path):
    out = tmp_path / "out.mp4"
    result = invoke("run", write_pipeline(), "-i", clip, "-o", out)
    assert result.exit_code == 0, result.output
    assert result.output.strip().endswith(f"-> {out}")
    assert result.output.startswith("24 frames in ")


def test_run_json_summary_and_set_override(write_pipeline, clip, tmp_path):
    out = tmp_path / "out.mkv"
    result = invoke("run", write_pipeline(), "-i", clip, "-o", out, "--json", "--set",
                    "sink.crf=30")
    summary = json.loads(result.output)
    assert summary["frames"] == 24 and summary["output"] == str(out)


def test_docs_reference_is_generated_from_the_declarations():
    from pathlib import Path

    reference = Path(__file__).parent.parent / "docs" / "reference.md"
    assert reference.read_text() == invoke("inspect", "--markdown").output, \
        "docs/reference.md is stale: run `make docs`"


def test_plugin_paths_on_the_command_line_are_relative_to_the_working_directory(
        tmp_path, monkeypatch):
    (tmp_path / "example.py").write_text((EXAMPLES / "moving_average.py").read_text())
    monkeypatch.chdir(tmp_path)
    result = invoke("inspect", "moving-average", "-p", "./example.py")
    assert result.exit_code == 0, result.output
    assert f"plugin '{tmp_path / 'example.py'}'" in result.output


def test_progress_line_shows_frames_fps_and_eta(capsys):
    from stabflow import bus
    from stabflow.cli import _Reporter

    reporter = _Reporter(quiet=False)
    reporter.tty = True
    messages = bus.Bus()
    reporter.attach(messages)
    messages.post(bus.Progress("runner", 50, 200, 25.0, "render"))
    messages.post(bus.Warning("motion", "frame 51: weak estimate (3 matches, fewer than 8)"))
    reporter.end_line()
    err = capsys.readouterr().err
    assert "50/200 frames" in err and "25.0 fps" in err and "ETA 0:06" in err
    assert "\nwarning: frame 51: weak estimate" in err
