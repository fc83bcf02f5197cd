"""Outputs with long names through ``stabflow run``: every name the file system takes is written
(its hidden temporary file is longer), one it does not take is one line naming it, and nothing
is left behind either way."""

import os

from click.testing import CliRunner

from media import leftovers, probe
from stabflow.cli import main
from stabflow.files import partials_of, temporary_path

NAME_MAX = os.pathconf("/tmp", "PC_NAME_MAX")


def run(pipeline, clip, output):
    return CliRunner().invoke(main, ["run", str(pipeline), "-i", str(clip), "-o", str(output),
                                     "-q"], catch_exceptions=False)


def test_an_output_name_at_the_file_systems_limit_is_written(write_pipeline, clip, tmp_path):
    pipeline = write_pipeline()
    for length in (250, NAME_MAX):
        output = tmp_path / ("a" * (length - 4) + ".mkv")
        result = run(pipeline, clip, output)
        assert result.exit_code == 0, result.output
        written = probe(output)
        assert len(written["pts"]) == 24
        assert written["format"] == "matroska,webm"  # the muxer chosen by the suffix
    assert leftovers(tmp_path) == []


def test_a_name_or_path_too_long_is_one_line_naming_it(write_pipeline, clip, tmp_path):
    pipeline = write_pipeline()
    for output in (tmp_path / ("b" * 256 + ".mp4"),
                   tmp_path.joinpath(*["d" * 200] * 21, "out.mp4")):  # 4,2xx characters
        result = run(pipeline, clip, output)
        assert result.exit_code == 1
        assert result.stderr.splitlines() == [
            f"stabflow: error: {output}: file name too long (the file system takes names of up "
            f"to {NAME_MAX} bytes, paths of up to 4095)"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pipeline.yaml"]


def test_a_failure_names_the_output_not_its_shortened_temporary_file(write_pipeline, clip,
                                                                     tmp_path):
    output = tmp_path / ("c" * 250)  # no suffix: no muxer for it
    result = run(write_pipeline(), clip, output)
    assert result.exit_code != 0
    assert result.stderr.splitlines()[-1].startswith(f"stabflow: error: output '{output}': ")
    assert leftovers(tmp_path) == []


def test_the_leftovers_of_a_long_name_are_found_and_only_its_own(tmp_path):
    """What a batch removes after a killed worker."""
    long, other = (tmp_path / ("e" * 245 + end) for end in ("1.mp4", "2.mp4"))
    short, dotted = tmp_path / "x.mp4", tmp_path / "x.y.mp4"
    made = {target: temporary_path(target) for target in (long, other, short, dotted)}
    assert len(made[long].name) <= NAME_MAX and made[long].name.endswith(".partial.mp4")
    for target, temporary in made.items():
        assert partials_of(target) == [temporary]
