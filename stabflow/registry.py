"""The stage registry plugins fill through ``stabflow_register_stages``."""

from __future__ import annotations

from .errors import PluginError
from .stage import KINDS, Stage, StageInfo
from .suggest import did_you_mean


class StageRegistry:
    """Stage classes by kind and name, each remembering the plugin that registered it."""

    def __init__(self, calling_plugin=lambda: "<unknown>"):
        self._stages: dict[str, dict[str, StageInfo]] = {kind: {} for kind in KINDS}
        self._calling_plugin = calling_plugin  # names the plugin whose hook is registering

    def register(self, stage_class: type[Stage]) -> None:
        """Add a stage class, attributed to the plugin whose registration hook calls this."""
        plugin = self._calling_plugin()
        for attribute in ("name", "kind", "description"):
            if not isinstance(getattr(stage_class, attribute, None), str):
                raise PluginError(
                    f"plugin '{plugin}': stage class {stage_class.__name__} has no {attribute}"
                )
        if stage_class.kind not in KINDS:
            raise PluginError(
                f"plugin '{plugin}': stage '{stage_class.name}' has unknown kind "
                f"'{stage_class.kind}' (kinds: {', '.join(KINDS)})"
            )
        existing = self._stages[stage_class.kind].get(stage_class.name)
        if existing is not None:
            raise PluginError(
                f"plugin '{plugin}': {stage_class.kind} stage '{stage_class.name}' is already "
                f"provided by plugin '{existing.plugin}'"
            )
        self._stages[stage_class.kind][stage_class.name] = StageInfo(stage_class, plugin)

    def get(self, kind: str, name: str, path: str) -> StageInfo:
        """The stage ``name`` of ``kind``; a ConfigError at YAML ``path`` if there is none."""
        from .errors import ConfigError

        known = self._stages[kind]
        if name not in known:
            hint = did_you_mean(name, known) or f" (available: {', '.join(sorted(known)) or 'none'})"
            raise ConfigError(path, f"unknown {kind} stage '{name}'{hint}")
        return known[name]

    def find(self, name: str) -> list[StageInfo]:
        """Every stage called ``name``, whatever its kind."""
        return [stages[name] for stages in self._stages.values() if name in stages]

    def by_kind(self) -> dict[str, list[StageInfo]]:
        return {kind: [stages[n] for n in sorted(stages)] for kind, stages in self._stages.items()}

    def names(self) -> list[str]:
        return sorted({name for stages in self._stages.values() for name in stages})
