"""The encoder: what it is given (:class:`Encoding`), how its settings are checked before any
media is opened (a probe on a small picture), and how settings it refuses for the input are
adapted, as FFmpeg's format negotiation would."""

from __future__ import annotations

import itertools
import re
from dataclasses import dataclass, replace
from fractions import Fraction

import av

from stabflow import Colour, VideoStream
from stabflow.errors import ConfigError, MediaError
from stabflow.pixels import best_pix_fmt, kind, subsampling

from .colour import CHROMA_LOCATIONS, FIELD_ORDERS, colour_values, encoded_colour, value_of
from .ffmpeg_log import ffmpeg_errors

# Encoders that log to stderr by themselves, not through FFmpeg's log (x265 prints its banner,
# settings and statistics each time it opens and closes): the option holding their parameters
# and the parameter that sets their level.
_OWN_LOGS = {"libx265": ("x265-params", "log-level")}
# Their level in a run (errors only, as FFmpeg's own log is kept) and in a probe (nothing).
_RUN_LOG_LEVEL, _PROBE_LOG_LEVEL = "error", "none"

# Encoders whose time base denominator is limited: MPEG-4 part 2 codes it in 16 bits.
_TIME_BASE_DENOMINATORS = {"mpeg4": (1 << 16) - 1}


@dataclass(frozen=True)
class Encoding:
    """What the encoder is given: the size (the pictures', unless padded or cropped to suit it),
    pixel format, colour description and time base, and the reformat arguments that turn the
    pictures into that format and colour."""

    width: int
    height: int
    pix_fmt: str
    colour: Colour
    conversion: dict
    time_base: Fraction


_ACCEPTED_SETTINGS: set[str] = set()  # of check_settings, so each is probed once a process


def check_settings(codec: av.Codec, props: dict, pix_fmt: str) -> None:
    """Open the encoder on a 64x64 picture with the settings; when it refuses, name the setting
    it refuses on its own (a preset or tune it does not know, say). Full range is tried where
    the encoder opens only so, as a run would (mjpeg). Settings it accepted once are not
    probed again: a run builds its stages again after validating them."""
    accepted = repr((codec.name, pix_fmt, sorted(props.items())))
    if accepted in _ACCEPTED_SETTINGS:
        return
    _check_refusal(codec, props, pix_fmt)
    _ACCEPTED_SETTINGS.add(accepted)


def _check_refusal(codec: av.Codec, props: dict, pix_fmt: str) -> None:
    info = VideoStream(64, 64, Fraction(25), Fraction(1, 25), pix_fmt)

    def tried(settings: dict, levels: str | None) -> str | None:
        encoding = Encoding(64, 64, pix_fmt, Colour(levels), {}, info.time_base)
        return refusal(codec.name, encoding, info, settings)

    reason = tried(props, None)
    if reason is None:
        return
    plain = {**props, "crf": None, "preset": None, "bitrate": None, "options": {}}
    levels = None if tried(plain, None) is None else "pc"
    if levels is not None:
        if tried(plain, levels) is not None:
            raise ConfigError("stages.sink.codec", f"encoder '{codec.name}' does not open on a "
                              f"64x64 {pix_fmt} picture ({reason})")
        reason = tried(props, levels)
        if reason is None:
            return
    alone = [(f"stages.sink.{key}", {**plain, key: props[key]}, props[key])
             for key in ("crf", "preset", "bitrate") if props[key] is not None]
    alone += [(f"stages.sink.options.{key}", {**plain, "options": {key: value}}, value)
              for key, value in props["options"].items()]
    for path, settings, value in alone:
        if tried(settings, levels) is not None:
            raise ConfigError(path, f"encoder '{codec.name}' refused '{value}' ({reason})")
    raise ConfigError("stages.sink", f"encoder '{codec.name}' refused these settings together "
                      f"({reason})")


def first_encoding(info: VideoStream, codec: av.Codec, props: dict) -> Encoding:
    """The encoding tried first: the pictures' size, the pixel format asked for or the nearest
    the encoder takes, and the input's colour and time base as far as the encoder can carry
    them."""
    pix_fmt = props["pix_fmt"] or best_pix_fmt(info.pix_fmt, codec)
    colour, conversion = encoded_colour(info.colour, info.pix_fmt, pix_fmt)
    return Encoding(info.width, info.height, pix_fmt, colour, conversion,
                    encoder_time_base(codec, info.time_base))


def negotiate(codec: av.Codec, info: VideoStream, refused: Encoding, props: dict,
              reason: str) -> Encoding:
    """An encoding the encoder takes, adapted from one it refused as FFmpeg's format negotiation
    would: the size padded or cropped (``odd_size``) to the multiples its chroma subsampling
    needs, and full-range YUV for an encoder that takes no other (mjpeg); else a MediaError
    naming the limit."""
    fmt = av.VideoFormat(refused.pix_fmt)
    size = (refused.width, refused.height)
    steps = subsampling(fmt)
    pad = props["odd_size"] == "pad"
    fitted = tuple(-(-n // step) * step if pad else n // step * step
                   for n, step in zip(size, steps))
    sizes = [size] + ([fitted] if fitted != size else [])
    ranges = [False] + ([True] if kind(fmt) == "YUV" and refused.colour.range != "pc" else [])
    for (width, height), full_range in list(itertools.product(sizes, ranges))[1:]:
        colour, conversion = encoded_colour(info.colour, info.pix_fmt, refused.pix_fmt,
                                            full_range)
        candidate = replace(refused, width=width, height=height, colour=colour,
                            conversion=conversion)
        if refusal(codec.name, candidate, info, props) is None:
            return candidate
    limit = f"; {refused.pix_fmt} needs {size_rule(fmt)}" if fitted != size else ""
    raise MediaError(f"stages.sink: encoder '{codec.name}' refused {size[0]}x{size[1]} "
                     f"{refused.pix_fmt}{limit} ({reason}; see stages.sink.options and pix_fmt)")


def size_rule(fmt: av.VideoFormat) -> str:
    """What a pixel format's chroma subsampling asks of the size: "even width and height"."""
    steps = subsampling(fmt)
    if steps == (2, 2):
        return "even width and height"
    return " and ".join(f"an even {name}" if step == 2 else f"a {name} divisible by {step}"
                        for name, step in zip(("width", "height"), steps) if step > 1)


def configure(ctx, encoding: Encoding, info: VideoStream, props: dict) -> None:
    """Tell an encoder (the output stream's, or a probe's) all it is given before it opens: size,
    format, timing, how the pictures are to be shown (colour, sample aspect ratio, field order,
    chroma location, which PyAV sets only as an option) and the user's settings."""
    ctx.width, ctx.height, ctx.pix_fmt = encoding.width, encoding.height, encoding.pix_fmt
    ctx.time_base = encoding.time_base
    ctx.framerate = info.fps or Fraction(25)
    for attribute, value in colour_values(encoding.colour).items():
        setattr(ctx, attribute, value)
    if info.pixel_aspect != 1:
        ctx.sample_aspect_ratio = info.pixel_aspect
    if info.field_order is not None:
        ctx.field_order = value_of(FIELD_ORDERS, info.field_order, "field order")
    if props["bitrate"]:
        ctx.bit_rate = parse_bitrate(props["bitrate"])
    options = encoder_options(ctx, props)
    location = encoding.colour.chroma_location
    if location is not None:
        value_of(CHROMA_LOCATIONS, location, "chroma location")
        options["chroma_sample_location"] = location
    ctx.options = _own_log_level(ctx.name, options, _RUN_LOG_LEVEL, override=False)


def _own_log_level(codec_name: str, options: dict, level: str, override: bool) -> dict:
    """``options`` setting the log level of an encoder that logs by itself to ``level``, unless
    the user's options set one and ``override`` is False."""
    if codec_name not in _OWN_LOGS:
        return options
    key, name = _OWN_LOGS[codec_name]
    params = options.get(key, "")
    if not override and re.search(rf"(^|:){name}=", params):
        return options
    return {**options, key: ":".join(filter(None, (params, f"{name}={level}")))}


def refusal(codec_name: str, encoding: Encoding, info: VideoStream, props: dict) -> str | None:
    """Why the encoder refuses to open with these settings, or None when it opens (a probe: a
    context of its own, on one thread)."""
    ctx = av.codec.CodecContext.create(codec_name, "w")
    configure(ctx, encoding, info, props)
    ctx.thread_count = 1
    ctx.options = _own_log_level(codec_name, ctx.options, _PROBE_LOG_LEVEL, override=True)
    with ffmpeg_errors() as reason:
        try:
            ctx.open()
        except av.error.FFmpegError as error:
            return reason(error)
    return None


def encoder_time_base(codec: av.Codec, time_base: Fraction) -> Fraction:
    """The input's time base, so pts stay exact; for an encoder that cannot code it, the finest
    one it can that keeps most of them exact, 1/d for the largest d within its limit dividing
    the input's denominator (1/90000 -> 1/45000), or a millisecond if finer. PyAV rescales each
    frame's pts to it."""
    limit = _TIME_BASE_DENOMINATORS.get(codec.canonical_name)
    if limit is None or time_base.denominator <= limit:
        return time_base
    divisor = next(d for d in range(limit, 0, -1) if time_base.denominator % d == 0)
    return min(Fraction(time_base.numerator, divisor), Fraction(1, 1000))


def encoder_options(ctx, props: dict) -> dict:
    """The options the encoder is opened with: crf and preset as set, else 18 and medium where
    it has them (crf not with a bitrate), and the user's raw options; a ConfigError names a
    setting the encoder has no option for."""
    names = {o.name for o in ctx.supported_options.private} | \
        {o.name for o in ctx.supported_options.generic}
    options = {}
    for key, automatic in (("crf", "18"), ("preset", "medium")):
        value = props[key]
        if value is not None:
            if key not in names:
                raise ConfigError(f"stages.sink.{key}", f"encoder '{ctx.name}' has no {key} option")
            options[key] = str(value)
        elif key in names and not (key == "crf" and props["bitrate"]):
            options[key] = automatic
    for key, value in props["options"].items():
        if key not in names:
            raise ConfigError(f"stages.sink.options.{key}",
                              f"encoder '{ctx.name}' has no such option")
        options[key] = str(value)
    return options


def parse_bitrate(text: str) -> int:
    """Bits per second of a bitrate such as 4M or 800k."""
    units = {"k": 1_000, "m": 1_000_000, "g": 1_000_000_000}
    try:
        scale = units.get(text[-1].lower(), 1)
        return int(float(text[:-1] if text[-1].lower() in units else text) * scale)
    except (ValueError, IndexError):
        raise ConfigError("stages.sink.bitrate",
                          f"expected a number such as 4M or 800k, got '{text}'") from None
