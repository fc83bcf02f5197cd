"""Pipeline validation happens before any media is opened, and every error names its YAML path."""

import re

import pytest

from conftest import EXAMPLES, TEST_STAGES
from stabflow.config import DEFAULT_STAGES, load_pipeline, preset_path
from stabflow.errors import ConfigError, PluginError, UsageError
from stabflow.properties import Property, parse_cli_value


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


@pytest.mark.parametrize("value, message", [
    ("[[0.1, 0.2, 0.3]]", "analysis.exclude[0]: must be [x, y, width, height] (numbers), got "
                          "[0.1, 0.2, 0.3]"),
    ("[[0.1, 0.2, 0.3, 0.4], [0, 0, 1.5, 0.1]]", "analysis.exclude[1]: x and y must be in "
                                                "[0, 1) and width and height in (0, 1]"),
    ("[[0, 0, 0.5, yes]]", "analysis.exclude[0]: must be [x, y, width, height] (numbers)"),
])
def test_excluded_regions_are_checked_naming_the_region(tmp_path, value, message):
    path = tmp_path / "p.yaml"
    path.write_text(f"analysis: {{exclude: {value}}}\n")
    assert error_of(path).startswith(f"{path}: {message}")


def test_an_exclusion_mask_is_read_at_validation_relative_to_the_pipeline(tmp_path):
    import cv2
    import numpy as np

    path = tmp_path / "p.yaml"
    path.write_text("analysis: {exclude_mask: mask.png}\n")
    assert error_of(path).startswith(f"{path}: analysis.exclude_mask: cannot read "
                                     f"'{tmp_path / 'mask.png'}': ")
    (tmp_path / "mask.png").write_text("not an image")
    assert error_of(path) == (f"{path}: analysis.exclude_mask: cannot read "
                              f"'{tmp_path / 'mask.png'}' as an image")
    cv2.imwrite(str(tmp_path / "mask.png"), np.full((4, 4), 255, np.uint8))
    assert load_pipeline(path).analysis["exclude_mask"] == str(tmp_path / "mask.png")


def test_stage_given_as_mapping_gets_properties_and_defaults(write_pipeline):
    config = load_pipeline(write_pipeline(stages={"features": {"name": "lk", "step": 4}}))
    assert config.stages["features"].props == {"step": 4}
    assert config.stages["sink"].props["codec"] is None  # the container's


@pytest.mark.parametrize("stages, expected", [
    ({"features": {"name": "lk", "step": 1}}, "stages.features.step: must be >= 2, got 1"),
    ({"features": {"name": "lk", "step": "big"}}, "stages.features.step: must be int, got str 'big'"),
    ({"features": {"name": "lk", "stepp": 3}},
     "stages.features.stepp: unknown property of features stage 'lk' (did you mean 'step'?)"),
    ({"smoother": "stil"}, "stages.smoother: unknown smoother stage 'stil' (did you mean 'still'?)"),
    ({"smoothr": "still"}, "stages.smoothr: unknown stage kind (did you mean 'smoother'?)"),
    ({"sink": {"name": "av", "crf": 99}}, "stages.sink.crf: must be <= 63, got 99"),
    ({"compensator": {"name": "warp", "border": "blur"}},  # a key of older pipeline files
     "stages.compensator.border: unknown property of compensator stage 'warp' (now "
     "stages.fill: black, replicate, reflect, keep, blur or mosaic)"),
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
    assert error_of(write_pipeline(), ["sink.crf"]) == "--set sink.crf: expected KEY=VALUE"
    assert error_of(write_pipeline(), ["sink..crf=1"]) == (
        "--set sink..crf=1: 'sink..crf' is not a key path (names joined by single dots, e.g. "
        "smoother.q_x)")


@pytest.mark.parametrize("text, value", [("no", "no"), ("off", "off"), ("Yes", "Yes"),
                                         ("y", "y"), ("true", True), ("False", False)])
def test_yaml_words_like_off_stay_strings(text, value):
    # YAML 1.1 would read `no` as false; a property expecting a string must still get 'no'.
    assert parse_cli_value(text) == value and type(parse_cli_value(text)) is type(value)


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


# -- stage constructors run at validation ----------------------------------------------------

FRAGILE_STAGES = '''
import stabflow
from stabflow import Property


class Fragile(stabflow.Smoother):
    name = "fragile"
    description = "Refuses limit 13 in its constructor."
    properties = (Property("mode", str, "a", "anything"),
                  Property("limit", int, 10, "anything but 13", minimum=0))

    def __init__(self, **props):
        super().__init__(**props)
        if self.props["limit"] == 13:
            raise ValueError("13 is\\nunlucky")

    def push(self, pose, reliable=True):
        return [pose]


class Doomed(stabflow.Smoother):
    name = "doomed"
    description = "Never constructs."

    def __init__(self, **props):
        raise RuntimeError("no way")


@stabflow.hookimpl
def stabflow_register_stages(registry):
    registry.register(Fragile)
    registry.register(Doomed)
'''


@pytest.fixture
def fragile(tmp_path):
    path = tmp_path / "fragile.py"
    path.write_text(FRAGILE_STAGES)
    return path


def test_a_constructor_refusing_a_setting_names_the_key_stage_and_plugin(write_pipeline, fragile):
    path = write_pipeline(plugins=[str(TEST_STAGES), str(fragile)],
                          stages={"smoother": {"name": "fragile", "mode": "b", "limit": 13}})
    assert error_of(path) == (f"{path}: stages.smoother.limit: smoother stage 'fragile' "
                              f"(plugin '{fragile}') refused it: ValueError: 13 is unlucky")
    assert load_pipeline(path, ["smoother.limit=12"]).stages["smoother"].props["limit"] == 12


def test_a_constructor_failing_with_its_defaults_blames_the_stage(write_pipeline, fragile):
    path = write_pipeline(plugins=[str(TEST_STAGES), str(fragile)],
                          stages={"smoother": "doomed"})
    assert error_of(path) == (f"{path}: stages.smoother: smoother stage 'doomed' (plugin "
                              f"'{fragile}') fails with its defaults: RuntimeError: no way")


def test_opencv_refusing_max_features_is_named_at_validation():
    message = error_of(None, ["features.grid=0", "features.max_features=999999999999"])
    assert message.startswith(
        "--set features.max_features=999999999999: stages.features.max_features: features "
        "stage 'sift' (plugin 'sift') refused it: cv2.error: ")
    assert "integer won't fit into a C int" in message and "\n" not in message


# -- floats as people write them -------------------------------------------------------------

@pytest.mark.parametrize("text, value", [
    ("1e-9", 1e-9), ("1e1", 10.0), ("1e3", 1000.0), ("-2.5E-3", -0.0025), (".5", 0.5),
    ("-.5", -0.5), ("+1e+3", 1000.0), ("1.0e9", 1e9), ("1_000.0", 1000.0), ("1.", 1.0),
    ("1", 1), ("1_000", 1000), ("e3", "e3"), ("1e", "1e"), ("1.2.3", "1.2.3"),
])
def test_numbers_are_read_as_written(text, value):
    parsed = parse_cli_value(text)
    assert parsed == value and type(parsed) is type(value)


def test_exponent_floats_reach_properties_from_files_and_overrides(write_pipeline):
    path = write_pipeline(stages={"smoother": {"name": "kalman", "q_theta": 1e-9, "q_x": 5e-3}})
    path.write_text(path.read_text().replace("1.0e-09", "1e-9").replace("0.005", "5e-3"))
    assert "1e-9" in path.read_text() and "5e-3" in path.read_text()
    props = load_pipeline(path).stages["smoother"].props
    assert (props["q_theta"], props["q_x"]) == (1e-9, 5e-3)
    props = load_pipeline(path, ["smoother.q_theta=2E-8", "smoother.q_y=.25"]).stages[
        "smoother"].props
    assert (props["q_theta"], props["q_y"]) == (2e-8, 0.25)


@pytest.mark.parametrize("text, shown", [(".inf", "inf"), ("-.inf", "-inf"), ("1e999", "inf")])
def test_infinite_floats_stay_refused(write_pipeline, text, shown):
    assert error_of(write_pipeline(), ["smoother=kalman", f"smoother.q_x={text}"]) == (
        f"--set smoother.q_x={text}: stages.smoother.q_x: must be a finite number, got {shown}")


# -- malformed files -------------------------------------------------------------------------

def write(tmp_path, text: str):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    return path


def test_a_control_character_is_one_line_with_its_position(tmp_path):
    path = write(tmp_path, "stages:\n  smoother: kal\x07man\n")
    assert error_of(path) == (f"{path}: YAML syntax error at line 2, column 16: unacceptable "
                              "character #x0007 (special characters are not allowed)")


@pytest.mark.parametrize("text", [
    "stages: " + "[" * 5000 + "]" * 5000,
    "stages: " + "{a: " * 5000 + "1" + "}" * 5000,
    "".join("  " * depth + "a:\n" for depth in range(5000)),
])
def test_deep_nesting_is_refused_with_its_position(tmp_path, text):
    message = error_of(write(tmp_path, text))
    assert re.fullmatch(r".*bad\.yaml: YAML syntax error at line \d+, column \d+: nested more "
                        r"than 100 levels deep", message)


def test_duplicate_keys_name_the_key_and_both_lines(tmp_path):
    path = write(tmp_path, "stages:\n  smoother:\n    name: kalman\n    q_x: 0.1\n"
                           "    name: still\n")
    assert error_of(path) == f"{path}: stages.smoother: duplicate key 'name' (lines 3 and 5)"
    top = write(tmp_path, "analysis: {width: 100}\nanalysis: {width: 200}\n")
    assert error_of(top) == f"{top}: duplicate key 'analysis' (lines 1 and 2)"
    assert error_of(None, ["sink.options={tune: film, tune: grain}"]) == (
        "--set sink.options={tune: film, tune: grain}: stages.sink.options: duplicate key "
        "'tune' (line 1, columns 2 and 14)")


def test_values_yaml_cannot_construct_and_runaway_aliases_are_yaml_errors(tmp_path):
    assert error_of(write(tmp_path, "input: 2001-13-45\n")).endswith(
        "bad.yaml: YAML syntax error at line 1, column 8: cannot read '2001-13-45': ValueError: "
        "month must be in 1..12")
    assert error_of(write(tmp_path, "stages: &a {features: *a}\n")).endswith(
        "bad.yaml: YAML syntax error at line 1, column 9: nested more than 100 levels deep "
        "through aliases")
    bomb = "a: &a [" + ", ".join(["x"] * 10) + "]\n"
    for name, previous in zip("bcdef", "abcde"):
        bomb += f"{name}: &{name} [" + ", ".join([f"*{previous}"] * 10) + "]\n"
    assert error_of(write(tmp_path, bomb)).endswith(
        "bad.yaml: YAML syntax error at line 1, column 35: aliases expand to more than 100000 "
        "values")


# -- messages name the override, not the file -----------------------------------------------

def test_override_errors_name_the_override(write_pipeline):
    path = write_pipeline()
    assert error_of(path, ["smoother=kalman", "smoother.q_x=-1"]) == (
        "--set smoother.q_x=-1: stages.smoother.q_x: must be >= 0, got -1")
    assert error_of(path, ["smoother=kalmn"]) == (
        "--set smoother=kalmn: stages.smoother: unknown smoother stage 'kalmn' (did you mean "
        "'kalman'?)")
    assert error_of(path, ["bogus.key=1"]) == "--set bogus.key=1: bogus: unknown key"
    # A key the file set stays the file's fault, even with overrides around it.
    assert error_of(write_pipeline(analysis={"width": 8}), ["sink.crf=20"]) == (
        f"{path}: analysis.width: must be >= 32, got 8")


def test_api_override_errors_name_the_override(write_pipeline):
    config = load_pipeline(write_pipeline())
    with pytest.raises(ConfigError) as caught:
        config.with_overrides({"sink.crf": 99})
    assert str(caught.value) == "override sink.crf=99: stages.sink.crf: must be <= 63, got 99"


# -- property declarations -------------------------------------------------------------------

@pytest.mark.parametrize("declaration, problem", [
    (dict(type=int, default=0, minimum=1), "must be >= 1, got 0"),
    (dict(type=float, default=2.0, maximum=1.0), "must be <= 1, got 2"),
    (dict(type=str, default="c", choices=("a", "b")), "must be one of a, b, got 'c'"),
    (dict(type=int, default="8"), "must be int, got str '8'"),
    (dict(type=int, default=None), "must be int, got null"),
])
def test_a_default_outside_its_own_declaration_is_refused(declaration, problem):
    with pytest.raises(ValueError) as caught:
        Property("radius", doc="frames", **declaration)
    assert str(caught.value) == (f"property 'radius': its default {declaration['default']!r} "
                                 f"is refused by its own declaration: {problem}")


def test_a_plugin_declaring_a_bad_default_fails_to_load_named(write_pipeline, tmp_path):
    plugin = tmp_path / "bad_default.py"
    plugin.write_text((EXAMPLES / "moving_average.py").read_text().replace(
        '"radius", int, 15', '"radius", int, 0'))
    with pytest.raises(PluginError) as caught:
        load_pipeline(write_pipeline(plugins=[str(TEST_STAGES), str(plugin)]))
    assert str(caught.value) == (
        f"plugin '{plugin}' failed to import: ValueError: property 'radius': its default 0 is "
        "refused by its own declaration: must be >= 1, got 0")


def test_mapping_defaults_are_not_shared_between_stages(write_pipeline):
    first = load_pipeline(write_pipeline()).stages["sink"]
    first.props["options"]["tune"] = "film"
    assert first.build().props["options"] == {}
    assert load_pipeline(write_pipeline()).stages["sink"].props["options"] == {}


# -- switching a stage -----------------------------------------------------------------------

@pytest.mark.parametrize("override", ["smoother.name=still", "smoother=still"])
def test_switching_a_stage_drops_the_old_stages_properties_with_a_note(write_pipeline, override):
    path = write_pipeline(stages={"smoother": {"name": "kalman", "q_x": 0.5, "window": 30}})
    notes = []
    config = load_pipeline(path, [override], note=notes.append)
    assert config.stages["smoother"].info.name == "still"
    assert notes == [f"loading plugin file {TEST_STAGES} (it runs as Python code)",
                     "stages.smoother switched from kalman to still; dropped q_x, window"]


def test_properties_set_after_a_switch_apply_to_the_new_stage(write_pipeline):
    path = write_pipeline(stages={"smoother": {"name": "kalman", "q_x": 0.5}})
    config = load_pipeline(path, ["smoother.name=moving-average", "smoother.radius=3"],
                           [EXAMPLES / "moving_average.py"])
    assert config.stages["smoother"].props == {"radius": 3}
    same = load_pipeline(path, ["smoother.name=kalman"]).stages["smoother"]
    assert same.props["q_x"] == 0.5


def test_switching_keeps_what_the_two_stages_share(write_pipeline):
    notes = []
    config = load_pipeline(preset_path("default"), ["smoother=gaussian"], note=notes.append)
    smoother = config.stages["smoother"]
    assert smoother.info.name == "gaussian"
    assert {key: smoother.props[key] for key in smoother.given} == {"max_crop": 0.1,
                                                                    "auto_crop": 0.12}
    assert notes == ["stages.smoother switched from kalman to gaussian; dropped mode, window, "
                     "model_x, model_y, model_theta, strength, ends; kept max_crop, auto_crop "
                     "(shared by both)"]
    # l1 declares max_crop with a default of its own: still the shared crop window.
    assert load_pipeline(preset_path("walking"), ["smoother=l1"]).stages["smoother"] \
        .props["max_crop"] == 0.25
    again = load_pipeline(preset_path("default"), ["smoother=gaussian", "smoother=kalman"])
    assert again.stages["smoother"].props["window"] == 48  # every key kalman's own again


# -- overrides win over the keys they make meaningless --------------------------------------

def test_a_key_the_user_sets_drops_the_presets_keys_it_makes_meaningless():
    notes = []
    config = load_pipeline(preset_path("default"), ["smoother.tripod=true"], note=notes.append)
    smoother = config.stages["smoother"]
    assert smoother.props["tripod"] is True and smoother.given == {"tripod", "max_crop",
                                                                   "auto_crop"}
    assert notes == ["dropped stages.smoother.ends, mode, model_theta, model_x, model_y, "
                     "strength and window from the pipeline: has no effect with tripod: true"]
    notes.clear()
    live = load_pipeline(preset_path("fast"), ["smoother.mode=causal"], note=notes.append)
    assert live.stages["smoother"].props["window"] is None
    assert notes == ["dropped stages.smoother.window from the pipeline: only applies to mode: "
                     "rts"]
    notes.clear()
    locked = load_pipeline(preset_path("tripod"), {"compensator.framing": "window"},
                           note=notes.append)
    assert locked.stages["compensator"].given == {"framing"}
    assert notes == ["dropped stages.compensator.max_crop from the pipeline: only applies to "
                     "framing: auto or adaptive (framing is window)",
                     "dropped stages.compensator.zoom_rate from the pipeline: only applies to "
                     "framing: adaptive (framing is window)"]
    # What the overrides left is the pipeline: more overrides start from it.
    assert locked.with_overrides({"sink.crf": 20}).stages["compensator"].props["max_crop"] is None


def test_unsetting_max_crop_drops_the_auto_crop_it_bounded():
    notes = []
    config = load_pipeline(preset_path("default"), ["smoother.max_crop=null"], note=notes.append)
    assert config.stages["smoother"].props["auto_crop"] is None
    assert notes == ["dropped stages.smoother.auto_crop from the pipeline: needs max_crop (the "
                     "largest crop it may choose)"]


def test_a_meaningless_key_the_user_sets_is_still_refused():
    assert error_of(preset_path("paper-basejump"), ["smoother.window=10"]) == (
        "--set smoother.window=10: stages.smoother.window: only applies to mode: rts")
    assert error_of(preset_path("tripod"), {"smoother.horizon_lock": True}) == (
        "override smoother.horizon_lock=True: stages.smoother.horizon_lock: has no effect with "
        "tripod: true (it holds roll too)")
    assert error_of(preset_path("default"), ["smoother.max_crop=null", "smoother.auto_crop=0.2"]
                    ).endswith("stages.smoother.auto_crop: needs max_crop (the largest crop it "
                               "may choose)")


def test_a_files_own_meaningless_key_is_refused_whatever_else_is_overridden(write_pipeline):
    path = write_pipeline(stages={"smoother": {"name": "kalman", "tripod": True, "window": 30}})
    assert error_of(path, ["smoother.max_crop=0.1"]) == (
        f"{path}: stages.smoother.window: has no effect with tripod: true")
    rigid = write_pipeline(stages={"motion": {"name": "rigid", "inlier_sigmas": 2.0}})
    assert load_pipeline(rigid, ["motion.refine=false"]).stages["motion"].given == {"refine"}


def test_a_motion_model_the_user_chooses_drops_what_its_path_makes_meaningless(write_pipeline):
    notes = []
    config = load_pipeline("pan", ["motion=translation"], note=notes.append)
    assert config.stages["smoother"].given == {"max_crop", "auto_crop"}
    assert notes == ["dropped stages.smoother.horizon_lock from the pipeline: has no effect on "
                     "a translation path (it has no roll θ)"]
    assert error_of("pan", ["motion=translation", "smoother.max_angle=2"]) == (
        "--set smoother.max_angle=2: stages.smoother.max_angle: has no effect on a translation "
        "path (it has no roll θ)")
    # In a file alone, found at validation, before any media is opened.
    path = write_pipeline(stages={"motion": "translation",
                                  "smoother": {"name": "gaussian", "horizon_lock": True}})
    assert error_of(path) == (f"{path}: stages.smoother.horizon_lock: has no effect on a "
                              "translation path (it has no roll θ)")


def test_of_two_ways_to_set_one_thing_the_users_wins(write_pipeline):
    notes = []
    crf = write_pipeline(stages={"sink": {"name": "av", "crf": 20}})
    sink = load_pipeline(crf, ["sink.bitrate=4M"], note=notes.append).stages["sink"]
    assert sink.given == {"bitrate"} and sink.props["crf"] is None
    assert notes[-1] == ("dropped stages.sink.crf from the pipeline: bitrate cannot be combined "
                         "with crf; set one")
    bitrate = write_pipeline(stages={"sink": {"name": "av", "bitrate": "4M"}})
    assert load_pipeline(bitrate, ["sink.crf=20"]).stages["sink"].given == {"crf"}
    both = write_pipeline(stages={"sink": {"name": "av", "bitrate": "4M", "crf": 20}})
    assert error_of(both, ["sink.preset=slow"]) == (
        f"{both}: stages.sink.bitrate: cannot be combined with crf; set one")


# -- null ------------------------------------------------------------------------------------

def test_null_unsets_a_key_so_its_default_applies():
    config = load_pipeline(preset_path("default"), ["smoother.ends=null", "analysis.width=null"])
    smoother = config.stages["smoother"]
    assert smoother.props["ends"] == "straight" and "ends" not in smoother.given
    assert config.analysis["width"] == 240
    api = load_pipeline(preset_path("tripod"), {"analysis.width": None, "smoother.tripod": None})
    assert api.analysis["width"] == 240 and api.stages["smoother"].props["tripod"] is False
    # The stage's name: the kind's default stage, keeping what the two share.
    drone = load_pipeline(preset_path("drone"), ["smoother.name=null"]).stages["smoother"]
    assert drone.info.name == "kalman" and drone.given == {"max_crop", "auto_crop"}


def test_null_is_the_documented_value_of_a_nullable_key():
    smoother = load_pipeline(preset_path("walking"), ["smoother.window=null",
                                                      "smoother.max_crop=null"]).stages["smoother"]
    assert smoother.props["window"] is None and smoother.props["max_crop"] is None
    assert {"window", "max_crop"} <= smoother.given  # set to null, not removed


def test_null_in_a_file_is_only_for_nullable_keys(write_pipeline):
    path = write_pipeline(stages={"smoother": {"name": "kalman", "ends": None}})
    assert error_of(path) == f"{path}: stages.smoother.ends: must be str, got null"


# -- presets by name ------------------------------------------------------------------------

def test_a_preset_loads_by_name_and_says_when_to_use_it(tmp_path, monkeypatch):
    from stabflow import Pipeline
    from stabflow.config import presets

    monkeypatch.chdir(tmp_path)
    walking = load_pipeline("walking", ["input=in.mp4"])
    assert walking.stages["smoother"].props["strength"] == 1.5
    assert walking.input == tmp_path / "in.mp4"  # a preset's relative paths: from here
    assert Pipeline.from_yaml("drone").config.stages["smoother"].info.name == "gaussian"
    assert presets()["walking"] == "Walking or running with the camera"
    assert set(presets()) == {path.stem for path in preset_path().parent.glob("*.yaml")}


def test_a_pipeline_that_is_neither_file_nor_preset_lists_the_presets(tmp_path, monkeypatch):
    from stabflow.config import presets

    monkeypatch.chdir(tmp_path)
    assert error_of("smoth") == ("smoth: no such pipeline file or preset (did you mean "
                                 f"'smooth'?); presets: {', '.join(presets())}")
    assert error_of("walking.yaml") == "walking.yaml: no such pipeline file"
    (tmp_path / "walking").write_text("stages: {smoother: gaussian}\n")
    assert load_pipeline("walking").stages["smoother"].info.name == "gaussian"  # the file wins


# -- file plugins ----------------------------------------------------------------------------

def test_plugin_files_are_named_once_before_they_run(write_pipeline):
    notes = []
    load_pipeline(write_pipeline(), (), [TEST_STAGES], note=notes.append)
    assert notes == [f"loading plugin file {TEST_STAGES} (it runs as Python code)"]


def test_plugin_files_can_be_refused(write_pipeline, monkeypatch):
    path = write_pipeline()
    refusal = ("plugin files are off (--no-file-plugins or STABFLOW_NO_FILE_PLUGINS=1), since "
               "a .py file runs as Python code")
    with pytest.raises(ConfigError) as caught:
        load_pipeline(path, file_plugins=False)
    assert str(caught.value) == f"{path}: plugins[0]: refused '{TEST_STAGES}': {refusal}"
    with pytest.raises(ConfigError) as caught:
        load_pipeline(None, (), ["./mine.py"], file_plugins=False)
    assert str(caught.value) == f"-p: refused './mine.py': {refusal}"
    monkeypatch.setenv("STABFLOW_NO_FILE_PLUGINS", "1")
    with pytest.raises(ConfigError, match=r"plugins\[0\]: refused"):
        load_pipeline(path)
    assert load_pipeline(None, (), ["stabflow_plugins.av"]).stages["sink"].info.name == "av"
    for off in ("true", "Yes", "on"):  # read as every stabflow switch is
        monkeypatch.setenv("STABFLOW_NO_FILE_PLUGINS", off)
        with pytest.raises(ConfigError, match=r"plugins\[0\]: refused"):
            load_pipeline(path)
    for on in ("false", "0", "off", ""):
        monkeypatch.setenv("STABFLOW_NO_FILE_PLUGINS", on)
        assert load_pipeline(path).file_plugins
    monkeypatch.setenv("STABFLOW_NO_FILE_PLUGINS", "maybe")
    with pytest.raises(UsageError, match=r"STABFLOW_NO_FILE_PLUGINS='maybe': expected 1, true"):
        load_pipeline(path)


def test_a_module_name_that_is_a_file_here_is_refused_with_file_plugins_off(tmp_path,
                                                                            monkeypatch):
    """``python -m`` puts the working directory on sys.path: ``plugins: [x]`` would run ./x.py."""
    (tmp_path / "sneaky.py").write_text("raise SystemExit('ran')\n")
    monkeypatch.chdir(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(ConfigError, match=r"-p: refused 'sneaky'"):
        load_pipeline(None, (), ["sneaky"], file_plugins=False)
