"""The package's layers, as its imports show them: each module imports only modules of its own
layer or an earlier one, the modules' imports (at any depth of a function) form no circle, and a
built-in plugin builds on the SDK alone, never on another plugin or the engine."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: In order: a module may import from its own layer and the ones before it.
LAYERS = {
    "base": {"errors", "suggest", "files", "locations", "bus", "geometry", "properties", "regions",
             "records", "environment", "pixels"},
    "stage SDK": {"media", "stage", "features", "smoothing", "motion", "synthetic", "clustered",
                  "warping", "filling"},
    "plugin machinery": {"registry", "hookspecs", "plugins"},
    "config": {"config", "pipelines"},
    "engine": {"engine"},
    "apps": {"batching", "metrics", "plot", "demo"},
    "cli": {"console", "cli", "__main__"},
}
ORDER = list(LAYERS)


def modules(package: str) -> dict[str, Path]:
    """Dotted name -> file, for every module of ``package`` (a folder under the root)."""
    found = {}
    for path in sorted((ROOT / package).rglob("*.py")):
        parts = path.relative_to(ROOT).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        found[name] = path
    return found


def imported(name: str, path: Path, known: set[str]) -> set[str]:
    """The modules of ``known`` that module ``name`` imports, anywhere in it."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    targets = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            targets.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")
                anchor = anchor[: len(anchor) - (node.level - 1)]
                base = ".".join(anchor + ([base] if base else []))
            targets.add(base)
            targets.update(f"{base}.{alias.name}" for alias in node.names)
    resolved = set()
    for target in targets:
        while target and target not in known:  # a name inside a module: the module
            target = target.rpartition(".")[0]
        if target and target != name:
            resolved.add(target)
    return resolved


def layer(name: str) -> str | None:
    """The layer of a ``stabflow`` module (None for the package itself, the public façade)."""
    parts = name.split(".")
    if len(parts) == 1:
        return None
    return next(layer for layer, members in LAYERS.items() if parts[1] in members)


def graph() -> dict[str, set[str]]:
    known = {**modules("stabflow"), **modules("stabflow_plugins")}
    return {name: imported(name, path, set(known)) for name, path in known.items()}


def test_every_module_has_a_layer():
    for name in modules("stabflow"):
        if name != "stabflow":
            assert layer(name) is not None, name


def test_no_module_imports_a_later_layer():
    wrong = []
    for name, targets in graph().items():
        if not name.startswith("stabflow.") or layer(name) is None:
            continue
        for target in targets:
            if target.startswith("stabflow.") and layer(target) is not None and \
                    ORDER.index(layer(target)) > ORDER.index(layer(name)):
                wrong.append(f"{name} ({layer(name)}) imports {target} ({layer(target)})")
    assert not wrong, "\n".join(wrong)


def test_imports_form_no_circle():
    edges = {name: {t for t in targets if t != "stabflow"} for name, targets in graph().items()}
    state: dict[str, str] = {}
    circles = []

    def visit(name: str, trail: list[str]) -> None:
        state[name] = "open"
        for target in sorted(edges.get(name, ())):
            if state.get(target) == "open":
                circles.append(" -> ".join(trail[trail.index(target):] + [target]))
            elif target not in state:
                visit(target, trail + [target])
        state[name] = "done"

    for name in sorted(edges):
        if name not in state:
            visit(name, [name])
    assert not circles, "\n".join(circles)


def test_a_builtin_plugin_builds_on_the_sdk_alone():
    allowed = {"base", "stage SDK"}
    wrong = []
    for name, targets in graph().items():
        if not name.startswith("stabflow_plugins"):
            continue
        package = name.split(".")[:2]
        for target in targets:
            if target.startswith("stabflow_plugins.") and target.split(".")[:2] != package:
                wrong.append(f"{name} imports another plugin, {target}")
            elif target.startswith("stabflow.") and layer(target) not in allowed:
                wrong.append(f"{name} imports {target} ({layer(target)})")
    assert not wrong, "\n".join(wrong)


def test_the_check_sees_a_circle_and_a_later_layer(tmp_path):
    """The walk itself: relative imports at any depth resolve to their modules."""
    (tmp_path / "a.py").write_text("def f():\n    from .b import thing\n")
    (tmp_path / "b.py").write_text("from . import a\n")
    known = {"stabflow.a", "stabflow.b"}
    assert imported("stabflow.a", tmp_path / "a.py", known) == {"stabflow.b"}
    assert imported("stabflow.b", tmp_path / "b.py", known) == {"stabflow.a"}
