"""stabflow's built-in stages, one module per stage family, each a plugin registered through
the ``stabflow`` entry-point group exactly as a third-party plugin is.

:data:`BUILTINS` repeats ``pyproject.toml``'s ``[project.entry-points.stabflow]`` (a test keeps
the two equal) for a source checkout that was never installed, which has no metadata to read
them from.
"""

BUILTINS = {
    "av": "stabflow_plugins.av",
    "sift": "stabflow_plugins.sift",
    "orb": "stabflow_plugins.orb",
    "klt": "stabflow_plugins.klt",
    "fuzzy": "stabflow_plugins.fuzzy",
    "clusterers": "stabflow_plugins.clusterers",
    "rigid": "stabflow_plugins.rigid",
    "motion_models": "stabflow_plugins.motion_models",
    "kalman": "stabflow_plugins.kalman",
    "gaussian": "stabflow_plugins.gaussian",
    "l1": "stabflow_plugins.l1",
    "warp": "stabflow_plugins.warp",
    "show": "stabflow_plugins.show",
    "fills": "stabflow_plugins.fills",
}
