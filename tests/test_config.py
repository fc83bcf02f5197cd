"""Pipeline validation happens before any media is opened, and every error names its YAML path."""

import pytest

from stabflow.config import DEFAULT_STAGES, load_pipeline
from stabflow.errors import ConfigError


def error_of(path, overrides=()):
    with pytest.raises(ConfigError) as caught:
        load_pipeline(path, overrides)
    return str(caught.value)


def test_omitted_stages_get_their_kinds_default(tmp_path):
    path = tmp_path / "p.yaml"
    path.write_text("analysis: {width: 320}\n")
    config = load_pipeline(path)
    assert {kind: s.info.name for kind, s in config.stages.items()} == DEFAULT_STAGES
    assert config.analysis["width"] == 320


def test_stage_given_as_mapping_gets_properties_and_defaults(write_pipeline):
    config = load_pipeline(write_pipeline(stages={"features": {"name": "lk", "step": 4}}))
    assert config.stages["features"].props == {"step": 4}
    assert config.stages["sink"].props["codec"] == "libx264"


@pytest.mark.parametrize("stages, expected", [
    ({"features": {"name": "lk", "step": 1}}, "stages.features.step: must be >= 2, got 1"),
    ({"features": {"name": "lk", "step": "big"}}, "stages.features.step: must be int, got str 'big'"),
    ({"features": {"name": "lk", "stepp": 3}},
     "stages.features.stepp: unknown property of features stage 'lk' (did you mean 'step'?)"),
    ({"smoother": "stil"}, "stages.smoother: unknown smoother stage 'stil' (did you mean 'still'?)"),
    ({"smoothr": "still"}, "stages.smoothr: unknown stage kind (did you mean 'smoother'?)"),
    ({"sink": {"name": "av", "crf": 99}}, "stages.sink.crf: must be <= 63, got 99"),
])
def test_stage_errors_name_their_yaml_path(write_pipeline, stages, expected):
    path = write_pipeline(stages=stages)
    assert error_of(path) == f"{path}: {expected}"


def test_unknown_top_level_key_suggests_the_right_one(write_pipeline):
    path = write_pipeline(analysys={"width": 100})
    assert error_of(path).endswith("analysys: unknown key (did you mean 'analysis'?)")


def test_analysis_width_is_range_checked(write_pipeline):
    assert error_of(write_pipeline(analysis={"width": 8})).endswith(
        "analysis.width: must be >= 32, got 8")


def test_yaml_syntax_error_gives_line_and_column(tmp_path):
    path = tmp_path / "broken.yaml"
    path.write_text("stages:\n  smoother: kalman\n  features: [sift\n")
    message = error_of(path)
    assert message.startswith(f"{path}: YAML syntax error at line 4, column 1")


def test_missing_and_non_mapping_pipeline_files(tmp_path):
    assert error_of(tmp_path / "nope.yaml").endswith("nope.yaml: no such pipeline file")
    listing = tmp_path / "list.yaml"
    listing.write_text("- a\n- b\n")
    assert "must be a mapping" in error_of(listing)


def test_overrides_reach_every_key(write_pipeline):
    config = load_pipeline(write_pipeline(), [
        "sink.crf=20", "stages.sink.preset=slow", "analysis.width=200",
        "features.step=5", "sink.options={tune: film}", "smoother=identity",
    ])
    assert config.stages["sink"].props["crf"] == 20
    assert config.stages["sink"].props["preset"] == "slow"
    assert config.stages["sink"].props["options"] == {"tune": "film"}
    assert config.analysis["width"] == 200
    assert config.stages["features"].props["step"] == 5
    assert config.stages["smoother"].info.name == "identity"


def test_bad_override_is_named(write_pipeline):
    assert error_of(write_pipeline(), ["analysis.width=-3"]).endswith(
        "analysis.width: must be >= 32, got -3")
    assert "--set: expected key=value" in error_of(write_pipeline(), ["sink.crf"])


def test_yaml_words_like_off_stay_strings(write_pipeline):
    # YAML 1.1 would read `no` as false; a property expecting a string must still get 'no'.
    config = load_pipeline(write_pipeline(), ["sink.preset=no"])
    assert config.stages["sink"].props["preset"] == "no"


def test_relative_input_output_are_relative_to_the_pipeline_file(write_pipeline, tmp_path):
    config = load_pipeline(write_pipeline(input="in.mp4", output="out/o.mkv"))
    assert config.input == tmp_path / "in.mp4"
    assert config.output == tmp_path / "out" / "o.mkv"


def test_settings_that_would_have_no_effect_are_refused(write_pipeline):
    tripod = write_pipeline(stages={"smoother": {"name": "kalman", "model_x": "zero",
                                                 "model_y": "zero", "model_theta": "zero"}})
    assert error_of(tripod, ["smoother.q_x=0.5"]).endswith(
        "stages.smoother.q_x: has no effect with model_x: zero")
    assert error_of(tripod, ["smoother.window=30"]).endswith(
        "stages.smoother.window: has no effect when every axis is zero")
    assert error_of(write_pipeline(), ["smoother=kalman", "smoother.mode=causal",
                                       "smoother.window=10"]).endswith(
        "stages.smoother.window: only applies to mode: rts")


def test_non_finite_numbers_are_refused(write_pipeline):
    assert error_of(write_pipeline(), ["smoother=kalman", "smoother.q_x=.nan"]).endswith(
        "stages.smoother.q_x: must be a finite number, got nan")


def test_paths_set_on_the_builtin_pipeline_are_relative_to_the_working_directory(
        tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    config = load_pipeline(None, ["input=in.mp4", "output=out.mp4"])
    assert (config.input, config.output) == (tmp_path / "in.mp4", tmp_path / "out.mp4")
