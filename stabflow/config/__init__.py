"""Pipeline files: loading, ``--set`` overrides and validation, all before any media is opened.

Every error is a :class:`~stabflow.errors.ConfigError` naming its YAML path, e.g.
``stages.smoother.q_x: must be > 0, got -1``, after the file or the override it comes from.

- :mod:`.keys`: what a pipeline file holds (top-level keys, analysis settings, default stages);
- :mod:`.presets`: the built-in presets, and a PIPELINE argument as a file or a preset's name;
- :mod:`.reading`: the YAML read safely;
- :mod:`.overrides`: ``--set`` parsed and applied, and what a switch of stage keeps;
- :mod:`.plugin_specs`: the plugins a pipeline names, and file plugins turned off;
- :mod:`.build`: the validated :class:`PipelineConfig` (:func:`build_config`,
  :func:`load_pipeline`).
"""

from .build import PipelineConfig, StageConfig, build_config, load_pipeline
from .keys import ANALYSIS_PROPERTIES, DEFAULT_STAGES, TOP_LEVEL_KEYS
from .overrides import Override, common_properties, parse_overrides
from .plugin_specs import NO_FILE_PLUGINS, file_plugins_allowed, resolve_plugin
from .presets import pipeline_file, preset_path, presets
from .reading import load_yaml

__all__ = ["ANALYSIS_PROPERTIES", "DEFAULT_STAGES", "NO_FILE_PLUGINS", "TOP_LEVEL_KEYS",
           "Override", "PipelineConfig", "StageConfig", "build_config", "common_properties",
           "file_plugins_allowed", "load_pipeline", "load_yaml", "parse_overrides",
           "pipeline_file", "preset_path", "presets", "resolve_plugin"]
