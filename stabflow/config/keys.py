"""What a pipeline file holds: its top-level keys, the analysis settings and the stage each kind
gets when the file names none."""

from __future__ import annotations

from ..properties import Property

DEFAULT_STAGES = {
    "source": "av",
    "features": "sift",
    "clusterer": "fuzzy",
    "motion": "rigid",
    "smoother": "kalman",
    "compensator": "warp",
    "fill": "black",
    "sink": "av",
}

ANALYSIS_PROPERTIES = (
    Property("width", int, 240, "width in pixels of the grey proxy frames motion is measured on "
             "(never upscaled; motion is scaled back to full resolution)", minimum=32),
    Property("threads", int, 0, "threads detecting features at once, one frame each, in "
             "order (matching, trust and the fit stay on one thread, so the motion is the same "
             "for any number); 0: one per core", minimum=0, maximum=64),
    Property("queue", int, 8, "most frames buffered between the decode, detect, process and "
             "encode threads (fewer where `memory` says)", minimum=1, maximum=256),
    Property("memory", float, 64.0, "MiB of decoded pictures the runner may hold: each queue "
             "between its threads up to an eighth (at least one frame), the smoother's lookahead "
             "up to half; a lookahead needing more makes the run decode the clip twice "
             "(analyse, then render) instead of holding its frames", minimum=0.0,
             exclusive_minimum=True),
    Property("exclude", list, [], "regions never used for motion (a burned-in overlay, a "
             "car's bonnet, landing gear): [x, y, width, height] each, in shares of the frame's "
             "width and height from its top-left corner (0 to 1)"),
    Property("exclude_mask", str, None, "image whose light pixels (above half grey) are never "
             "used for motion, stretched to the frame; relative to the pipeline file",
             nullable=True),
)

TOP_LEVEL_KEYS = {
    "input": "the video to stabilize (relative paths are relative to the pipeline file)",
    "output": "where to write the result (same rule)",
    "plugins": "modules or .py files to load as plugins, besides the installed ones",
    "analysis": "how motion is measured: " + ", ".join(p.name for p in ANALYSIS_PROPERTIES),
    "stages": "the stage of each kind, by name or as {name: ..., property: value}",
}
