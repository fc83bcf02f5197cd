"""Colour and field order by FFmpeg's names (as ffprobe prints them), to and from the values
PyAV's frames and codec contexts hold, and how pictures are converted for an encoder that
cannot take them as they are (RGB as YUV, full range)."""

from __future__ import annotations

from dataclasses import replace

import av
from av.video.reformatter import ColorRange, Colorspace

from stabflow import Colour
from stabflow.errors import MediaError
from stabflow.pixels import subsampling

# FFmpeg's names of its colour and field-order values (libavutil/pixfmt.h, libavcodec/defs.h);
# unspecified values have no entry.
RANGES = {1: "tv", 2: "pc"}
MATRICES = {0: "gbr", 1: "bt709", 4: "fcc", 5: "bt470bg", 6: "smpte170m", 7: "smpte240m",
            8: "ycgco", 9: "bt2020nc", 10: "bt2020c", 11: "smpte2085", 12: "chroma-derived-nc",
            13: "chroma-derived-c", 14: "ictcp"}
PRIMARIES = {1: "bt709", 4: "bt470m", 5: "bt470bg", 6: "smpte170m", 7: "smpte240m", 8: "film",
             9: "bt2020", 10: "smpte428", 11: "smpte431", 12: "smpte432", 22: "ebu3213"}
TRANSFERS = {1: "bt709", 4: "bt470m", 5: "bt470bg", 6: "smpte170m", 7: "smpte240m",
             8: "linear", 9: "log100", 10: "log316", 11: "iec61966-2-4", 12: "bt1361e",
             13: "iec61966-2-1", 14: "bt2020-10", 15: "bt2020-12", 16: "smpte2084",
             17: "smpte428", 18: "arib-std-b67"}
CHROMA_LOCATIONS = {1: "left", 2: "center", 3: "topleft", 4: "top", 5: "bottomleft",
                    6: "bottom"}
FIELD_ORDERS = {1: "progressive", 2: "tt", 3: "bb", 4: "tb", 5: "bt"}


def colour_of(frame: av.VideoFrame) -> Colour:
    """The frame's colour tags by FFmpeg's names (None where unspecified)."""
    return Colour(RANGES.get(frame.color_range), MATRICES.get(frame.colorspace),
                  PRIMARIES.get(frame.color_primaries), TRANSFERS.get(frame.color_trc))


def colour_values(colour: Colour) -> dict:
    """The colour tags as PyAV's frame and codec-context attributes take them (FFmpeg's values)."""
    tags = {"color_range": (RANGES, colour.range), "colorspace": (MATRICES, colour.matrix),
            "color_primaries": (PRIMARIES, colour.primaries),
            "color_trc": (TRANSFERS, colour.transfer)}
    values = {}
    for attribute, (names, name) in tags.items():
        if name is not None:
            values[attribute] = value_of(names, name, attribute)
    return values


def value_of(names: dict, name: str, what: str) -> int:
    """FFmpeg's value of one of its names (``names``: one of the tables above)."""
    for value, known in names.items():
        if known == name:
            return value
    raise MediaError(f"stages.sink: the source's {what} '{name}' is not one FFmpeg names "
                     f"({', '.join(names.values())})")


def encoded_colour(colour: Colour, picture_fmt: str, encoded_fmt: str,
                   full_range: bool = False) -> tuple[Colour, dict]:
    """How the encoded video is to be shown, and the reformat arguments that make the pictures
    so: the input's colour, except that RGB pictures an encoder takes only as YUV become BT.709
    limited-range YUV, YUV encoded as RGB is full-range RGB, yuvj formats (and ``full_range``)
    are full range, and resampled chroma has no known siting."""
    source, encoded = av.VideoFormat(picture_fmt), av.VideoFormat(encoded_fmt)
    if subsampling(source) != subsampling(encoded):
        colour = replace(colour, chroma_location=None)
    rgb_in, rgb_out = source.is_rgb, encoded.is_rgb
    if rgb_out and not rgb_in:
        return replace(colour, range="pc", matrix="gbr"), {}
    target = replace(colour, range="tv", matrix="bt709") if rgb_in and not rgb_out else colour
    if encoded_fmt.startswith("yuvj") or full_range:
        target = replace(target, range="pc")
    conversion = {}
    if target.matrix != colour.matrix:
        conversion["dst_colorspace"] = Colorspace.ITU709
    if target.range != colour.range:
        conversion["dst_color_range"] = ColorRange.JPEG if target.range == "pc" else \
            ColorRange.MPEG
    return target, conversion
