"""What a container (muxer) can hold and how it stores time: the codecs it takes, the audio
encoder to transcode into where it cannot hold the input's audio, and its timestamp quirks."""

from __future__ import annotations

import functools
import io
from pathlib import Path

import av

from stabflow.errors import MediaError
from stabflow.locations import FILE, PIPE, STANDARD, STREAM, URL, Location

# Containers whose muxer would shift every stream so that the first packet (often an audio
# priming packet before 0, as mp4 demuxes AAC) starts at 0; they store negative times as they are.
KEEP_NEGATIVE_TS = {"matroska", "webm"}

# Containers that store no presentation timestamps: the encoder must not reorder frames.
NO_PTS_FORMATS = {"avi"}

# Containers where HEVC is tagged hvc1 (parameter sets in the sample description), as players
# (QuickTime, Safari, iOS) want it, rather than FFmpeg's default hev1.
HVC1 = {"mp4", "mov"}

AUDIO_FALLBACKS = ("aac", "libopus", "libvorbis", "libmp3lame", "flac", "pcm_s16le")


#: The video encoder for a container when the pipeline names none: H.264 where it is held,
#: else the first of these the muxer holds (webm: VP9; gif: GIF).
VIDEO_ENCODERS = ("libx264", "libvpx-vp9", "gif")


def muxer_for(target: Location, container: str | None) -> str | None:
    """The muxer that writes ``target``: ``container`` when set, else the one FFmpeg picks by
    the name (its extension); None when it picks none. Nothing is opened."""
    if container:
        return container
    if target.kind not in (FILE, PIPE, URL) or not Path(target.text).suffix:
        return None  # standard output, a stream: the name says nothing
    try:
        output = av.open(target.text, "w")  # opens nothing until a header is written
    except ValueError:
        return None
    with output:
        return output.format.name


def video_encoder(target: Location | None, container: str | None, codec: str | None) -> str:
    """The encoder for ``target`` (None: not known yet): ``codec`` when the pipeline names
    one, else the container's (:data:`VIDEO_ENCODERS`)."""
    if codec:
        return codec
    muxer = container or (muxer_for(target, None) if target is not None else None)
    if muxer is not None:
        for name in VIDEO_ENCODERS:
            if can_hold(muxer, av.Codec(name, "w")):
                return name
    return VIDEO_ENCODERS[0]


def unwritable(target: Location, container: str | None, codec: str) -> str | None:
    """Why ``codec`` video cannot be written to ``target`` (the output the user named) with
    ``container`` (None: by the name): no muxer for the name, or one that cannot hold the
    codec; None when it can be."""
    muxer = muxer_for(target, container)
    if muxer is None:
        if target.kind in (STANDARD, STREAM):
            named = "standard output" if target.kind == STANDARD else "a stream"
            return (f"output '{target}': {named} has no name to choose a container by; give "
                    "one with --format or stages.sink.container (mpegts, matroska, ...)")
        suffix = Path(target.text).suffix
        named = f"extension {suffix}" if suffix else "a name without extension"
        return (f"output '{target}': FFmpeg has no container for {named}; set "
                "stages.sink.container (mp4, matroska, mov, ...; --format) or name the output "
                "with an extension such as .mp4")
    if not can_hold(muxer, av.Codec(codec, "w")):
        return (f"output '{target}': {muxer} cannot hold '{codec}' video; set "
                "stages.sink.container to one that can (matroska holds most) or choose "
                "another stages.sink.codec")
    return None


#: Codecs muxers hold beyond what FFmpeg's query lists for them: the MPEG-TS muxer answers
#: only with its defaults (MPEG-2 video, MP2 audio), though it writes these too.
UNLISTED = {"mpegts": ("h264", "hevc", "mpeg1video", "mpeg4", "av1", "aac", "mp3", "ac3",
                       "eac3", "opus", "dvb_subtitle")}


def can_hold(format_name: str, codec: av.Codec) -> bool:
    """Whether the muxer can store ``codec``'s streams (decoder and encoder names differ, e.g.
    srt and subrip, so codecs are compared by id)."""
    return codec.id in _held_codec_ids(format_name)


@functools.lru_cache(maxsize=None)
def _held_names(format_name: str) -> frozenset:
    with av.open(io.BytesIO(), "w", format=format_name) as container:
        return frozenset(container.supported_codecs) | frozenset(UNLISTED.get(format_name, ()))


@functools.lru_cache(maxsize=None)
def _held_codec_ids(format_name: str) -> frozenset:
    return frozenset(codec.id for codec in _held_codecs(format_name))


@functools.lru_cache(maxsize=None)
def _held_codecs(format_name: str) -> tuple:
    names = _held_names(format_name)
    held = []
    for name in names:
        for mode in ("r", "w"):
            try:
                held.append(av.Codec(name, mode))
                break
            except (av.error.FFmpegError, ValueError):
                continue
    return tuple(held)


def holds_audio(format_name: str) -> bool:
    """Whether the muxer holds any audio at all (gif does not)."""
    return any(codec.type == "audio" for codec in _held_codecs(format_name))


def audio_encoder(format_name: str, wanted: str) -> str:
    """``wanted`` if the muxer holds it, else the first usual encoder it does (webm: opus)."""
    for name in (wanted, *AUDIO_FALLBACKS):
        try:
            codec = av.Codec(name, "w")
        except (av.error.FFmpegError, ValueError):
            continue
        if can_hold(format_name, codec):
            return name
    raise MediaError(f"stages.sink.audio_codec: {format_name} holds none of "
                     f"{', '.join((wanted, *AUDIO_FALLBACKS))}")
