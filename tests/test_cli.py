"""The command line: inspect, validate, run, version; one-line errors without tracebacks."""

import json
import re

import pytest
from click.testing import CliRunner

from conftest import EXAMPLES, TEST_STAGES
from media import probe
from stabflow import __version__
from stabflow.cli import main

NOTE = f"note: loading plugin file {TEST_STAGES} (it runs as Python code)"


def invoke(*args, env=None):
    return CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False, env=env)


def test_version():
    result = invoke("--version")
    assert result.exit_code == 0 and __version__ in result.output


def test_inspect_lists_every_stage_by_kind_with_its_plugin():
    result = invoke("inspect")
    assert result.exit_code == 0
    lines = result.output.splitlines()
    for title, stage, plugin in [
            ("Feature backends", "klt", "klt"), ("Clusterers", "fuzzy", "fuzzy"),
            ("Motion models", "affine", "motion_models"), ("Smoothers", "gaussian", "gaussian"),
            ("Compensators", "show", "show"), ("Sources", "av", "av"), ("Sinks", "av", "av")]:
        heading = next(i for i, line in enumerate(lines) if line.startswith(title))
        assert lines[heading + 1].split()[0] == stage  # sorted by name
        assert lines[heading + 1].endswith(f"[plugin: {plugin}]")
    assert "  kalman " in result.output and "[plugin: kalman]" in result.output


@pytest.mark.parametrize("backend, gives", [("sift", "yes"), ("orb", "yes"), ("klt", "no")])
def test_inspect_says_whether_a_feature_backend_gives_orientation(backend, gives):
    result = invoke("inspect", backend)
    assert result.exit_code == 0 and f"\nOrientation: {gives} (" in result.output
    described = json.loads(invoke("inspect", backend, "--json").output)
    assert described["traits"]["orientation"].startswith(gives)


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
    assert [s["name"] for s in everything["smoother"]] == ["gaussian", "kalman", "l1"]


def test_inspect_unknown_stage_is_a_usage_error_that_suggests():
    result = invoke("inspect", "kalmann")
    assert result.exit_code == 2 and result.stdout == ""
    assert result.stderr == "stabflow: error: no stage named 'kalmann' (did you mean 'kalman'?)\n"


def test_validate_ok_and_error_exit_codes(write_pipeline):
    good = invoke("validate", write_pipeline())
    assert good.exit_code == 0 and ": ok (source=av, features=lk" in good.stdout
    bad = invoke("validate", write_pipeline(), "--set", "features.step=0")
    assert bad.exit_code == 2 and bad.stdout == ""
    assert bad.stderr.splitlines() == [
        NOTE, "stabflow: error: --set features.step=0: stages.features.step: must be >= 2, got 0"]


def test_run_prints_a_one_line_summary(write_pipeline, clip, tmp_path):
    out = tmp_path / "out.mp4"
    result = invoke("run", write_pipeline(), "-i", clip, "-o", out)
    assert result.exit_code == 0, result.output
    assert result.stdout.strip().endswith(f"-> {out}")
    assert result.stdout.startswith("24 frames in ")
    assert result.stderr.splitlines() == [NOTE]


def test_run_json_summary_and_set_override(write_pipeline, clip, tmp_path):
    out = tmp_path / "out.mkv"
    result = invoke("run", write_pipeline(), "-i", clip, "-o", out, "--json", "--set",
                    "sink.crf=30")
    summary = json.loads(result.stdout)
    assert summary["frames"] == 24 and summary["output"] == str(out)


def test_docs_reference_is_generated_from_the_declarations():
    from pathlib import Path

    reference = Path(__file__).parent.parent / "docs" / "reference.md"
    assert reference.read_text() == invoke("inspect", "--markdown").stdout, \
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
    from stabflow.console import Reporter as _Reporter

    reporter = _Reporter(quiet=False)
    reporter.tty = True
    messages = bus.Bus()
    reporter.attach(messages)
    messages.post(bus.Progress("runner", 50, 200, 25.0, "render"))
    messages.post(bus.Warning("motion", "frame 51: weak estimate (3 matches, fewer than 8)"))
    reporter.end_line()
    err = capsys.readouterr().err
    assert "50/200 frames" in err and "25.0 fps" in err and "ETA" in err
    assert "\nwarning: frame 51: weak estimate" in err


def assert_fails(result, code: int, line: str, stdout: str = "") -> None:
    """Failed with ``code``: ``line`` is the last line on stderr (notes may come before it)."""
    assert result.exit_code == code
    assert result.stderr.splitlines()[-1] == line
    assert all(text.startswith("note: ") for text in result.stderr.splitlines()[:-1])
    assert result.stdout == stdout


SIFT_OVERFLOW = ("stages.features.max_features: features stage 'sift' (plugin 'sift') refused "
                 "it: cv2.error: OpenCV")


def test_a_stage_constructor_refusing_a_setting_is_a_pipeline_error(tmp_path):
    target = tmp_path / "x.mp4"
    for command in (["validate", EXAMPLES.parent / "stabflow" / "pipelines" / "default.yaml"],
                    ["run", "-i", tmp_path / "clip.mp4", "-o", target]):
        result = invoke(*command, "--set", "features.grid=0",
                        "--set", "features.max_features=999999999999")
        assert result.exit_code == 2 and result.stdout == ""
        assert result.stderr.startswith(
            f"stabflow: error: --set features.max_features=999999999999: {SIFT_OVERFLOW}")
        assert len(result.stderr.splitlines()) == 1
    assert list(tmp_path.iterdir()) == []


def test_json_errors_come_out_as_json_on_stdout_too(tmp_path):
    result = invoke("run", "-i", tmp_path / "clip.mp4", "-o", tmp_path / "x.mp4", "--json",
                    "--set", "sink.crf=99")
    message = "--set sink.crf=99: stages.sink.crf: must be <= 63, got 99"
    assert_fails(result, 2, f"stabflow: error: {message}",
                 json.dumps({"error": message, "exit_code": 2}) + "\n")
    message = "no stage named 'kalmann' (did you mean 'kalman'?)"
    assert_fails(invoke("inspect", "kalmann", "--json"), 2, f"stabflow: error: {message}",
                 json.dumps({"error": message, "exit_code": 2}) + "\n")
    assert '--json Print the summary as JSON. On failure: {"error": MESSAGE, "exit_code": N}' in \
        " ".join(invoke("run", "--help").stdout.split())


def test_a_missing_input_is_a_usage_error(write_pipeline, tmp_path):
    assert_fails(invoke("run", write_pipeline(), "-o", tmp_path / "x.mp4"), 2,
                 "stabflow: error: no input: give -i/--input or 'input:' in the pipeline")


def test_help_gives_the_exit_codes():
    text = " ".join(invoke("--help").stdout.split())
    assert "2 pipeline, plugin or usage error" in text and "143 after SIGTERM" in text


def test_plugin_files_are_named_once_and_can_be_refused(write_pipeline, tmp_path):
    path = write_pipeline()
    twice = invoke("validate", path, "-p", TEST_STAGES)
    assert twice.exit_code == 0 and twice.stderr.splitlines() == [NOTE]
    refused = (f"refused '{TEST_STAGES}': plugin files are off (--no-file-plugins or "
               "STABFLOW_NO_FILE_PLUGINS=1), since a .py file runs as Python code")
    assert_fails(invoke("validate", path, "--no-file-plugins"), 2,
                 f"stabflow: error: {path}: plugins[0]: {refused}")
    assert_fails(invoke("run", path, "-i", tmp_path / "in.mp4", "-o", tmp_path / "x.mp4",
                        env={"STABFLOW_NO_FILE_PLUGINS": "1"}), 2,
                 f"stabflow: error: {path}: plugins[0]: {refused}")
    assert_fails(invoke("inspect", "lk", "-p", TEST_STAGES, "--no-file-plugins"), 2,
                 f"stabflow: error: -p: {refused}")
    assert not (tmp_path / "x.mp4").exists()


def test_quiet_runs_print_no_notes(write_pipeline, tmp_path):
    result = invoke("run", write_pipeline(), "-q", "-o", tmp_path / "x.mp4")
    assert result.stderr.splitlines() == [
        "stabflow: error: no input: give -i/--input or 'input:' in the pipeline"]


@pytest.mark.parametrize("switch", ["smoother=identity", "smoother.name=identity"])
def test_switching_a_stage_on_the_command_line_says_what_it_dropped(write_pipeline, switch):
    path = write_pipeline(stages={"smoother": {"name": "kalman", "q_x": 0.5, "window": 30}})
    result = invoke("validate", path, "--set", switch)
    assert result.exit_code == 0 and "smoother=identity" in result.stdout
    assert result.stderr.splitlines() == [
        NOTE, "note: stages.smoother switched from kalman to identity; dropped q_x, window"]


def test_the_reference_says_how_set_switches_a_stage():
    text = " ".join(invoke("inspect", "--markdown").stdout.split())
    assert ("`--set smoother=NAME` or `--set smoother.name=NAME` switches a stage: the properties "
            "both stages share") in text
    assert "`--set KEY=null` unsets a key whose type has no null, so its default applies" in text


# -- presets by name -------------------------------------------------------------------------

PRESETS = ("default, drone, fast, full, handheld, live, pan, paper-basejump, paper, smooth, "
           "tripod, walking")


def test_run_help_lists_the_presets_with_when_to_use_them():
    text = invoke("run", "--help").stdout
    assert "Presets:" in text
    assert re.search(r"\n  walking +Walking or running with the camera\n", text)
    assert re.search(r"\n  drone +Drone, gimbal or vehicle footage\n", text)
    assert "an existing file wins over a preset of the same name" in " ".join(text.split())
    assert "[PIPELINE] IN MOTION" in invoke("render", "--help").stdout


def test_presets_work_by_name_in_every_command(clip, tmp_path):
    out, motion = tmp_path / "out.mp4", tmp_path / "motion.json"
    ran = invoke("run", "walking", "-i", clip, "-o", out, "-q")
    assert ran.exit_code == 0, ran.output
    assert len(probe(out)["pts"]) == 24
    assert invoke("validate", "walking").stdout.startswith("walking: ok (source=av, ")
    analysed = invoke("analyze", "walking", clip, "-o", motion, "-q")
    assert analysed.exit_code == 0, analysed.output
    # The override: the user's tripod drops the keys of the preset it makes idle.
    rendered = invoke("render", "walking", clip, motion, "-o", tmp_path / "r.mp4",
                      "--set", "smoother.tripod=true")
    assert rendered.exit_code == 0, rendered.output
    assert rendered.stderr.splitlines() == [
        "note: dropped stages.smoother.mode, strength and window from the pipeline: has no "
        "effect with tripod: true"]
    assert len(probe(tmp_path / "r.mp4")["pts"]) == 24
    plotted = invoke("plot", "walking", motion, "-o", tmp_path / "p.png")
    assert plotted.exit_code == 0 and (tmp_path / "p.png").stat().st_size > 0
    batched = invoke("batch", "walking", clip, "-o", tmp_path / "batch", "-q")
    assert batched.exit_code == 0, batched.output
    assert len(probe(tmp_path / "batch" / clip.name)["pts"]) == 24


def test_a_preset_name_takes_no_input_file(clip, tmp_path):
    result = invoke("analyze", "walking", "-o", tmp_path / "m.json")
    assert result.exit_code == 2 and "Error: missing IN" in result.stderr


def test_an_existing_file_wins_over_a_preset_name(write_pipeline, clip, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    write_pipeline("walking")  # a pipeline file called walking: validate reads it
    result = invoke("validate", "walking")
    assert result.exit_code == 0 and "smoother=still" in result.stdout
    (tmp_path / "walking").write_bytes(clip.read_bytes())  # a video called walking: an input
    result = invoke("analyze", "walking", "-o", tmp_path / "m.json", "-q")
    assert result.exit_code == 0, result.output
    assert (tmp_path / "m.json").is_file()


@pytest.mark.parametrize("arguments", [("run", "walkng", "-i", "in.mp4", "-o", "out.mp4"),
                                       ("validate", "walkng"),
                                       ("render", "walkng", "in.mp4", "m.json", "-o", "o.mp4"),
                                       ("batch", "walkng", "in.mp4", "-o", "out")])
def test_a_name_that_is_neither_lists_the_presets(arguments, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    result = invoke(*arguments)
    assert result.exit_code == 2 and result.stdout == ""
    assert result.stderr.splitlines() == [
        f"stabflow: error: walkng: no such pipeline file or preset (did you mean 'walking'?); "
        f"presets: {PRESETS}"]
    assert list(tmp_path.iterdir()) == []
