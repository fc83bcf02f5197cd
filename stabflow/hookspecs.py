"""Every hook stabflow calls, in one place. Plugins implement them with ``@stabflow.hookimpl``."""

from __future__ import annotations

from typing import TYPE_CHECKING

import pluggy

if TYPE_CHECKING:
    from .registry import StageRegistry
    from .records import PipelineInfo, RunSummary

hookspec = pluggy.HookspecMarker("stabflow")


@hookspec
def stabflow_register_stages(registry: StageRegistry) -> None:
    """Register stage classes with ``registry.register(StageClass)``.

    Called once per plugin manager, for built-in and third-party plugins alike.
    """


@hookspec
def stabflow_start_pipeline(info: PipelineInfo) -> None:
    """A run has opened its input and started its stages, and is about to process frames;
    ``info`` names the stages, input and output and says whether it takes two passes."""


@hookspec
def stabflow_finish_pipeline(info: PipelineInfo, summary: RunSummary) -> None:
    """A run has finished and its output is in place; ``summary`` holds its figures."""
