"""Pixel formats by FFmpeg's names: which ones pictures are warped in, which one an encoder is
given, and what their samples hold (kind, chroma subsampling, bit depth, the value of black).

The source, the sink and :class:`stabflow.Picture` agree through these: a picture's planes are
in one of :data:`PLANAR`, chosen by :func:`working_format` from the decoder's format, and the
sink encodes them in :func:`best_pix_fmt` of what its encoder takes.
"""

from __future__ import annotations

import av

# Planar formats warped as they are (every plane one component, so a warp resamples each plane
# on its own); any other is converted to the nearest of them by working_format.
PLANAR = ("yuv420p", "yuvj420p", "yuv422p", "yuvj422p", "yuv444p", "yuvj444p", "yuv420p10le",
          "yuv422p10le", "yuv444p10le", "yuv420p12le", "yuv422p12le", "yuv444p12le",
          "yuv444p16le", "gray", "gray10le", "gray12le", "gray16le", "gbrp", "gbrp10le",
          "gbrp12le", "gbrp16le")

# The chroma subsampling RGB pictures become where the encoder takes no RGB: 4:2:0, as players
# expect of H.264 and HEVC (High 4:4:4 is refused by many).
RGB_AS_YUV = (2, 2)


def working_format(fmt: av.VideoFormat) -> str:
    """The planar format pictures are warped in: the decoder's own when planar, else the
    nearest planar one of the same kind that loses nothing (nv12 -> yuv420p, rgb24 -> gbrp,
    p010le -> yuv420p10le), so no colour conversion is made."""
    if fmt.name in PLANAR:
        return fmt.name
    own_kind, own_subsampling, own_depth = kind(fmt), subsampling(fmt), depth(fmt.name)

    def cost(name: str) -> tuple:
        other = subsampling(av.VideoFormat(name))
        coarser = other[0] > own_subsampling[0] or other[1] > own_subsampling[1]
        return coarser, depth(name) < own_depth, other != own_subsampling, depth(name)

    return min((name for name in PLANAR if kind(av.VideoFormat(name)) == own_kind
                and not name.startswith("yuvj")), key=cost)


def best_pix_fmt(source: str, codec: av.Codec) -> str:
    """The pictures' format if the encoder takes it, else the nearest it does: never grey for
    pictures in colour, nor a palette format (gif takes both; it gets rgb8), of the same kind (RGB, grey, YUV) first, then of
    no lower depth, then of the same chroma subsampling, where
    RGB pictures for an encoder taking no RGB aim at :data:`RGB_AS_YUV` (a PNG encoded by
    libx264 becomes yuv420p, not yuv444p)."""
    supported = [f.name for f in codec.video_formats or ()]
    if not supported or source in supported:
        return source
    # A palette format needs a palette with each picture, which conversion does not make.
    supported = [name for name in supported if not av.VideoFormat(name).has_palette] or supported
    fmt = av.VideoFormat(source)
    own_kind, own_subsampling, own_depth = kind(fmt), subsampling(fmt), depth(source)
    if own_kind == "RGB" and not any(kind(av.VideoFormat(name)) == "RGB" for name in supported):
        own_subsampling = RGB_AS_YUV

    def cost(name: str) -> tuple:
        other = av.VideoFormat(name)
        return (kind(other) == "grey" != own_kind, kind(other) != own_kind,
                depth(name) < own_depth,
                own_kind != "grey" and subsampling(other) != own_subsampling,
                abs(depth(name) - own_depth), len(other.components) != len(fmt.components))

    return min(supported, key=cost)


def kind(fmt: av.VideoFormat) -> str:
    """``"RGB"`` (palette formats too), ``"grey"`` (with or without alpha) or ``"YUV"``."""
    if fmt.is_rgb or fmt.has_palette:
        return "RGB"
    return "grey" if len(fmt.components) <= 2 else "YUV"


def subsampling(fmt: av.VideoFormat) -> tuple[int, int]:
    """Luma samples per chroma sample across and down ((1, 1) without chroma)."""
    return 64 // fmt.chroma_width(64), 64 // fmt.chroma_height(64)


def depth(fmt_name: str) -> int:
    """Bits per sample (the deepest component's)."""
    return max(c.bits for c in av.VideoFormat(fmt_name).components)


def black(fmt_name: str, full_range: bool) -> list[float]:
    """Each plane's sample value of black: 0 in RGB and full-range luma (yuvj and grey formats
    are full range whatever ``full_range`` says), 16 in limited-range luma, mid-scale in chroma
    (scaled to the bit depth)."""
    fmt = av.VideoFormat(fmt_name)
    planes = max(component.plane for component in fmt.components) + 1
    if fmt.is_rgb:
        return [0] * planes
    bits = depth(fmt_name)
    full = fmt_name.startswith(("yuvj", "gray")) or full_range
    return [0 if full else 16 << (bits - 8)] + [128 << (bits - 8)] * (planes - 1)
