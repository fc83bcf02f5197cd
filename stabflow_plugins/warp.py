"""Compensator ``warp``: equation (9) at full resolution, one warp per plane, with framing that
hides the borders (:class:`stabflow.warping.WarpingCompensator`, whose stage this is)."""

from __future__ import annotations

from stabflow import hookimpl
from stabflow.warping import WarpingCompensator


class WarpCompensator(WarpingCompensator):
    """The warping compensator as the SDK defines it, registered as ``warp``."""

    name = "warp"
    description = ("Warp of every plane (eq. 9) with framing (none, fixed, auto or adaptive "
                   "zoom); what remains uncovered goes to the pipeline's fill.")
    example = "stages:\n  compensator: {name: warp, framing: auto, max_crop: 0.1}"


@hookimpl
def stabflow_register_stages(registry):
    registry.register(WarpCompensator)
