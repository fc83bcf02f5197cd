"""Plugins: built-ins arrive through entry points like any third-party plugin, and every plugin
failure names the plugin."""

import importlib.metadata

import numpy as np
import pytest

from conftest import EXAMPLES, TEST_STAGES
from media import probe
from stabflow import Pipeline
from stabflow.errors import PluginError, StabflowError, UsageError
from stabflow.plugins import PluginSet

BUILTINS = {("source", "av"): "av", ("sink", "av"): "av", ("features", "sift"): "sift",
            ("features", "orb"): "orb", ("features", "klt"): "klt",
            ("clusterer", "fuzzy"): "fuzzy", ("clusterer", "ransac"): "clusterers",
            ("clusterer", "none"): "clusterers", ("motion", "rigid"): "rigid",
            ("smoother", "kalman"): "kalman", ("smoother", "gaussian"): "gaussian",
            ("smoother", "l1"): "l1", ("compensator", "warp"): "warp",
            ("compensator", "show"): "show",
            **{("fill", name): "fills"
               for name in ("black", "replicate", "reflect", "keep", "blur", "mosaic")},
            **{("motion", name): "motion_models"
               for name in ("translation", "similarity", "affine", "homography")}}


def registered(plugins: PluginSet) -> dict:
    return {(kind, info.name): info.plugin
            for kind, infos in plugins.registry.by_kind().items() for info in infos}


def test_builtin_stages_come_from_the_stabflow_entry_point_group():
    assert registered(PluginSet()) == BUILTINS


def test_every_stages_lazy_imports_name_modules_that_import():
    """A batch's workers import them ahead (a name that fails there is skipped silently)."""
    import importlib

    stages = [info.cls for infos in PluginSet().registry.by_kind().values() for info in infos]
    lazy = {module for cls in stages for module in cls.lazy_imports}
    assert {"stabflow_plugins.kalman.filterpy_kalman", "scipy.optimize"} <= lazy
    for module in sorted(lazy):
        importlib.import_module(module)


def test_autoload_switch_keeps_the_builtins_and_drops_third_party_entry_points(monkeypatch):
    real = list(importlib.metadata.entry_points(group="stabflow"))
    broken = importlib.metadata.EntryPoint("shiny", "shiny_missing_module", "stabflow")
    monkeypatch.setattr("stabflow.plugins.entry_points", lambda group: real + [broken])
    with pytest.raises(PluginError, match="plugin 'shiny'"):
        PluginSet()
    monkeypatch.setenv("STABFLOW_DISABLE_PLUGIN_AUTOLOAD", "1")
    assert registered(PluginSet()) == BUILTINS
    with_file = registered(PluginSet([str(TEST_STAGES)]))
    assert set(with_file) - set(BUILTINS) == {
        ("features", "lk"), ("clusterer", "everyone"), ("motion", "median-shift"),
        ("smoother", "identity"), ("smoother", "still"), ("compensator", "shift")}


def test_the_builtins_load_from_a_checkout_that_was_never_installed(monkeypatch):
    """No distribution metadata at all (a bare source checkout on sys.path): the built-in
    stages are registered under the same plugin names as their entry points give."""
    monkeypatch.setattr("stabflow.plugins.entry_points", lambda group: [])
    assert registered(PluginSet()) == BUILTINS
    monkeypatch.setenv("STABFLOW_DISABLE_PLUGIN_AUTOLOAD", "1")
    assert registered(PluginSet()) == BUILTINS


def test_the_builtin_list_is_the_projects_entry_points():
    tomllib = pytest.importorskip("tomllib")
    from stabflow_plugins import BUILTINS as DECLARED

    project = tomllib.loads((EXAMPLES.parent / "pyproject.toml").read_text())
    assert project["project"]["entry-points"]["stabflow"] == DECLARED
    installed = {e.name: e.value for e in importlib.metadata.entry_points(group="stabflow")
                 if e.dist.name == "stabflow"}
    assert installed == DECLARED


@pytest.mark.parametrize("value, autoload", [("", True), ("0", True), ("false", True),
                                             ("No", True), ("1", False), ("true", False),
                                             ("ON", False)])
def test_the_autoload_switch_reads_true_and_false_as_people_write_them(monkeypatch, value,
                                                                       autoload):
    theirs = importlib.metadata.EntryPoint("shiny", "shiny_missing_module", "stabflow")
    real = list(importlib.metadata.entry_points(group="stabflow"))
    monkeypatch.setattr("stabflow.plugins.entry_points", lambda group: real + [theirs])
    monkeypatch.setenv("STABFLOW_DISABLE_PLUGIN_AUTOLOAD", value)
    if autoload:
        with pytest.raises(PluginError, match="plugin 'shiny'"):
            PluginSet()
    else:
        assert registered(PluginSet()) == BUILTINS


def test_an_unreadable_autoload_switch_is_refused_by_name(monkeypatch):
    monkeypatch.setenv("STABFLOW_DISABLE_PLUGIN_AUTOLOAD", "maybe")
    with pytest.raises(UsageError, match="STABFLOW_DISABLE_PLUGIN_AUTOLOAD='maybe': expected"):
        PluginSet()


def test_plugins_load_from_module_names():
    plugins = PluginSet(["stages_for_tests"])  # tests/ is on sys.path
    assert registered(plugins)[("smoother", "still")] == "stages_for_tests"
    assert registered(plugins)[("smoother", "kalman")] == "kalman"


def write_plugin(tmp_path, name, body):
    path = tmp_path / f"{name}.py"
    path.write_text("import numpy as np\nimport stabflow\nfrom stabflow import hookimpl\n" + body)
    return str(path)


def test_duplicate_stage_names_name_both_plugins(tmp_path):
    clash = write_plugin(tmp_path, "clash", """
class Kalman(stabflow.Smoother):
    name = "kalman"
    description = "another kalman"
@hookimpl
def stabflow_register_stages(registry):
    registry.register(Kalman)
""")
    with pytest.raises(PluginError) as caught:
        PluginSet([clash])
    # pluggy calls the plugin registered last first: the file plugin registered before 'kalman'.
    assert str(caught.value) == ("plugin 'kalman': smoother stage 'kalman' is already "
                                 f"provided by plugin '{clash}'")


def test_plugin_that_fails_to_import_is_named(tmp_path):
    broken = write_plugin(tmp_path, "broken", "import does_not_exist\n")
    with pytest.raises(PluginError, match=r"plugin '.*broken.py' failed to import: "
                                          r"ModuleNotFoundError"):
        PluginSet([broken])
    with pytest.raises(PluginError, match="plugin 'no_such_module' failed to import"):
        PluginSet(["no_such_module"])
    with pytest.raises(PluginError, match="no such file"):
        PluginSet([str(tmp_path / "missing_plugin.py")])


def test_entry_point_that_fails_to_import_is_named(monkeypatch):
    broken = importlib.metadata.EntryPoint("shiny", "shiny_missing_module", "stabflow")
    monkeypatch.setattr("stabflow.plugins.entry_points", lambda group: [broken])
    with pytest.raises(PluginError, match=r"plugin 'shiny' \(shiny_missing_module\) failed "
                                          r"to import: ModuleNotFoundError"):
        PluginSet()


def test_registration_hook_that_raises_is_named(tmp_path):
    raising = write_plugin(tmp_path, "raising", """
@hookimpl
def stabflow_register_stages(registry):
    raise RuntimeError("boom")
""")
    with pytest.raises(PluginError, match=r"raising.py': stabflow_register_stages raised "
                                          r"RuntimeError: boom"):
        PluginSet([raising])


def test_stage_without_a_declaration_is_refused(tmp_path):
    bare = write_plugin(tmp_path, "bare", """
class Nameless(stabflow.Smoother):
    description = "no name"
@hookimpl
def stabflow_register_stages(registry):
    registry.register(Nameless)
""")
    with pytest.raises(PluginError, match="stage class Nameless has no name"):
        PluginSet([bare])


def test_start_and_finish_hooks_see_the_run(tmp_path, write_pipeline, clip):
    events = tmp_path / "events.txt"
    watcher = write_plugin(tmp_path, "watcher", f"""
@hookimpl
def stabflow_start_pipeline(info):
    open({str(events)!r}, "a").write(f"start {{info.stages['smoother']}} {{info.two_pass}}\\n")
@hookimpl
def stabflow_finish_pipeline(info, summary):
    open({str(events)!r}, "a").write(f"finish {{summary.frames}}\\n")
""")
    Pipeline.from_yaml(write_pipeline(), plugins=[watcher]).run(clip, tmp_path / "out.mp4")
    assert events.read_text() == "start still False\nfinish 24\n"


def test_hook_that_raises_is_named_and_leaves_no_output(tmp_path, write_pipeline, clip):
    angry = write_plugin(tmp_path, "angry", """
@hookimpl
def stabflow_start_pipeline(info):
    raise ValueError("not today")
""")
    with pytest.raises(StabflowError, match=r"angry.py': stabflow_start_pipeline raised "
                                            r"ValueError: not today"):
        Pipeline.from_yaml(write_pipeline(), plugins=[angry]).run(clip, tmp_path / "out.mp4")
    assert not list(tmp_path.glob("*.mp4"))


def test_example_smoother_plugin_runs_from_a_file(tmp_path, write_pipeline, clip):
    """The documented example: a moving average that holds back `radius` frames."""
    pipeline = write_pipeline(plugins=[str(TEST_STAGES), str(EXAMPLES / "moving_average.py")],
                              stages={"smoother": {"name": "moving-average", "radius": 3}})
    summary = Pipeline.from_yaml(pipeline).run(clip, tmp_path / "out.mp4")
    assert summary.frames == 24 and len(probe(tmp_path / "out.mp4")["pts"]) == 24
    # The desired path is the centred average of the measured one (clipped at the ends).
    path, desired = summary.path, summary.desired
    for t in (0, 10, 23):
        low, high = max(0, t - 3), min(24, t + 4)
        np.testing.assert_allclose(desired[t], path[low:high].mean(axis=0))
    # The textured test clip pans 1 px/frame in x: a 7-frame average of a ramp is the ramp.
    assert np.abs(desired[5:19, 0] - path[5:19, 0]).max() < 0.6


def test_two_packages_declaring_one_entry_point_name_are_refused(monkeypatch):
    ours = importlib.metadata.EntryPoint("kalman", "stabflow_plugins.kalman", "stabflow")
    theirs = importlib.metadata.EntryPoint("kalman", "their_package.kalman", "stabflow")
    monkeypatch.setattr("stabflow.plugins.entry_points", lambda group: [ours, ours, theirs])
    with pytest.raises(PluginError, match=r"plugin 'kalman' is declared twice: "
                                          r"stabflow_plugins.kalman and their_package.kalman"):
        PluginSet()


def test_hooks_are_called_through_pluggy_order_wrappers_and_all(tmp_path):
    """tryfirst/trylast order registrations, and a wrapper sees the whole call, as pluggy says."""
    log = tmp_path / "log.txt"
    early = write_plugin(tmp_path, "early", f"""
class A(stabflow.Smoother):
    name = "a-smoother"
    description = "a"
@hookimpl(trylast=True)
def stabflow_register_stages(registry):
    open({str(log)!r}, "a").write("last ")
    registry.register(A)
""")
    late = write_plugin(tmp_path, "late", f"""
@hookimpl(tryfirst=True)
def stabflow_register_stages(registry):
    open({str(log)!r}, "a").write("first ")
@hookimpl(wrapper=True)
def stabflow_start_pipeline(info):
    open({str(log)!r}, "a").write("before ")
    result = yield
    open({str(log)!r}, "a").write("after")
    return result
""")
    plugins = PluginSet([early, late])
    assert log.read_text() == "first last "
    assert registered(plugins)[("smoother", "a-smoother")] == early
    plugins.call("stabflow_start_pipeline", info=None)
    assert log.read_text() == "first last before after"


def test_a_plugin_implementing_no_hook_a_misspelt_one_or_registering_nothing_is_refused(tmp_path):
    empty = write_plugin(tmp_path, "empty", "def stabflow_register_stages(registry):\n    pass\n")
    with pytest.raises(PluginError, match=r"empty.py': implements no stabflow hook"):
        PluginSet([empty])
    idle = write_plugin(tmp_path, "idle", "@hookimpl\ndef stabflow_register_stages(registry):\n"
                                          "    pass\n")
    with pytest.raises(PluginError, match=r"idle.py': stabflow_register_stages registered no "
                                          r"stage"):
        PluginSet([idle])
    typo = write_plugin(tmp_path, "typo", "@hookimpl\ndef stabflow_register_stage(registry):\n"
                                          "    pass\n")
    with pytest.raises(PluginError, match=r"typo.py': .*stabflow_register_stage"):
        PluginSet([typo])


def test_every_hookspec_is_typed_documented_and_in_the_plugin_guide():
    import inspect

    from stabflow import hookspecs

    guide = (EXAMPLES.parent / "docs" / "plugins.md").read_text()
    specs = [name for name, _ in inspect.getmembers(hookspecs, inspect.isfunction)
             if name.startswith("stabflow_")]
    assert len(specs) >= 3
    for name in specs:
        function = getattr(hookspecs, name)
        assert function.__doc__ and len(function.__doc__) > 40, name
        assert all(p.annotation is not p.empty
                   for p in inspect.signature(function).parameters.values()), name
        assert f"`{name}" in guide, f"{name} is not documented in docs/plugins.md"
