"""PyAV source and sink: decode anything FFmpeg reads, encode with the user's settings, and
carry every other stream and all timing through untouched.

Following PyAV's own examples: ``av.open`` as a context, ``thread_type = "AUTO"``, packets of
non-video streams remuxed as they are, pts and time base handed to the encoder, encoder flushed.
"""

from __future__ import annotations

import functools
import itertools
from dataclasses import replace
from fractions import Fraction
from pathlib import Path

import av
import numpy as np
from av.video.reformatter import ColorRange, Colorspace

from stabflow import (Colour, Frame, InputStreams, PassthroughStream, Picture, Property, Sink,
                      Source, VideoStream, hookimpl)
from stabflow.bus import Warning as BusWarning
from stabflow.errors import ConfigError, MediaError

# Planar formats warped as they are; anything else is converted to the entry it maps to.
_PLANAR = {"yuv420p", "yuvj420p", "yuv422p", "yuvj422p", "yuv444p", "yuvj444p", "gray",
           "yuv420p10le", "yuv422p10le", "yuv444p10le", "yuv420p12le", "yuv422p12le",
           "yuv444p12le", "gray10le", "gray12le", "gray16le", "yuv444p16le",
           "gbrp", "gbrp10le", "gbrp12le", "gbrp16le"}

# Containers whose muxer would shift every stream so that the first packet (often an audio
# priming packet before 0, as mp4 demuxes AAC) starts at 0; they store negative times as they are.
_KEEP_NEGATIVE_TS = {"matroska", "webm"}

# Containers that store no presentation timestamps: the encoder must not reorder frames.
_NO_PTS_FORMATS = {"avi"}

# FFmpeg's names of its colour and field-order values (libavutil/pixfmt.h, libavcodec/defs.h),
# as ffprobe prints them; unspecified values have no entry.
_RANGES = {1: "tv", 2: "pc"}
_MATRICES = {0: "gbr", 1: "bt709", 4: "fcc", 5: "bt470bg", 6: "smpte170m", 7: "smpte240m",
             8: "ycgco", 9: "bt2020nc", 10: "bt2020c", 11: "smpte2085", 12: "chroma-derived-nc",
             13: "chroma-derived-c", 14: "ictcp"}
_PRIMARIES = {1: "bt709", 4: "bt470m", 5: "bt470bg", 6: "smpte170m", 7: "smpte240m", 8: "film",
              9: "bt2020", 10: "smpte428", 11: "smpte431", 12: "smpte432", 22: "ebu3213"}
_TRANSFERS = {1: "bt709", 4: "bt470m", 5: "bt470bg", 6: "smpte170m", 7: "smpte240m",
              8: "linear", 9: "log100", 10: "log316", 11: "iec61966-2-4", 12: "bt1361e",
              13: "iec61966-2-1", 14: "bt2020-10", 15: "bt2020-12", 16: "smpte2084",
              17: "smpte428", 18: "arib-std-b67"}
_CHROMA_LOCATIONS = ("left", "center", "topleft", "top", "bottomleft", "bottom")  # 1, 2, ...
_FIELD_ORDERS = {1: "progressive", 2: "tt", 3: "bb", 4: "tb", 5: "bt"}


def _working_format(fmt: av.VideoFormat) -> str:
    """The planar format pictures are warped in: the decoder's own when planar, else the planar
    format of the same kind (RGB as gbrp, YUV as yuv444p) so no colour conversion is made."""
    if fmt.name in _PLANAR:
        return fmt.name
    depth = max(component.bits for component in fmt.components)
    if fmt.is_rgb or fmt.has_palette:
        return "gbrp" if depth <= 8 else "gbrp16le"
    if len(fmt.components) <= 2:  # grey, grey + alpha
        return "gray" if depth <= 8 else "gray16le"
    return "yuv444p" if depth <= 8 else "yuv444p16le"


def _depth(fmt_name: str) -> int:
    return max(c.bits for c in av.VideoFormat(fmt_name).components)


class AvReader:
    """An open input. Iterating yields :class:`Frame` s and, unless ``video_only``, the packets of
    the other streams (PyAV packets: ``packet.stream_index`` is the ``index`` of their
    :class:`PassthroughStream`), in demux order. Stops with a bus warning at undecodable data.

    ``streams.video.pix_fmt`` is the planar format of the pictures (the decoder's own where it
    is planar, see :func:`_working_format`); ``streams.video.colour`` holds the first decoded
    frame's tags. PyAV exposes no chroma location, so it stays None.
    """

    def __init__(self, path: Path, video_only: bool, threads: int, post):
        self._post = post
        self.path = path
        try:
            self.container = av.open(str(path))
        except av.error.FFmpegError as error:
            raise MediaError(f"{path}: not a media file FFmpeg can read ({_reason(error)})") from None
        if not self.container.streams.video:
            kinds = sorted({s.type for s in self.container.streams}) or ["no streams"]
            self.container.close()
            raise MediaError(f"{path}: has no video stream (found: {', '.join(kinds)})")
        try:
            self._prepare(video_only, threads)
        except BaseException:
            self.container.close()
            raise

    def _prepare(self, video_only: bool, threads: int) -> None:
        self.video = self.container.streams.video[0]
        self.video.thread_type = "AUTO"
        self.video.codec_context.thread_count = threads
        ctx = self.video.codec_context
        if not ctx.width or not ctx.height or ctx.format is None:
            raise MediaError(f"{self.path}: video stream has no decodable picture")
        others = [] if video_only else [
            s for s in self.container.streams if s.index != self.video.index
            and s.type in ("audio", "subtitle")]
        self.frames_read = 0
        self._last_time = None
        # Decode up to the first picture now: it carries the display rotation, the decoder's
        # pixel format and the colour tags the sink needs before writing its header, and a file
        # with no decodable picture fails before any output.
        self._items = self._demux(others)
        self._primed = []
        for item in self._items:
            self._primed.append(item)
            if isinstance(item, av.VideoFrame):
                break
        else:
            raise MediaError(f"{self.path}: no video frame could be decoded")
        self._working = _working_format(item.format)
        self.streams = InputStreams(self._describe(item), tuple(map(_passthrough, others)),
                                    dict(self.container.metadata))

    def _describe(self, first: av.VideoFrame) -> VideoStream:
        stream = self.video
        rate = stream.average_rate or stream.guessed_rate
        duration = None
        if stream.duration is not None and stream.time_base:
            duration = float(stream.duration * stream.time_base)
        elif self.container.duration:
            duration = self.container.duration / av.time_base
        frames = stream.frames or (round(duration * rate) if duration and rate else None)
        return VideoStream(first.width, first.height, Fraction(rate) if rate else None,
                           stream.time_base, self._working, frames or None, duration,
                           stream.sample_aspect_ratio or Fraction(1), int(first.rotation or 0),
                           _FIELD_ORDERS.get(stream.codec_context.field_order),
                           _colour_of(first))

    def __iter__(self):
        items, self._primed = self._primed, []
        for item in itertools.chain(items, self._items):
            yield self._frame(item) if isinstance(item, av.VideoFrame) else item

    def _demux(self, others):
        """Packets of the other streams and decoded video frames (PyAV's), in demux order."""
        try:
            for packet in self.container.demux(self.video, *others):
                if packet.stream.index != self.video.index:
                    if packet.size:
                        yield packet
                    continue
                try:
                    decoded = packet.decode()
                except av.error.InvalidDataError as error:
                    # One corrupt packet costs its picture, not the rest of the file (as ffmpeg).
                    self._post(BusWarning("source", f"{self.path}: skipped undecodable video "
                                          f"data after frame {self.frames_read}: "
                                          f"{_reason(error)}", self.frames_read))
                    continue
                yield from decoded
        except av.error.FFmpegError as error:
            self._post(BusWarning("source", f"{self.path}: stopped reading at frame "
                                  f"{self.frames_read}: {_reason(error)}", self.frames_read))
            yield from self._drain()
            return
        self._check_complete()

    def _drain(self):
        """The pictures still inside the decoder after a read error (reordering delay)."""
        try:
            yield from self.video.decode(None)
        except av.error.FFmpegError:
            pass

    def _check_complete(self) -> None:
        """Warn when the video ends well before the container says it does (a cut file whose
        demuxer just hits the end, as Matroska's does)."""
        declared, rate = self.streams.video.duration, self.streams.video.fps
        if self._last_time is None or not declared:
            return
        start = self.video.start_time
        start = float(start * self.video.time_base) if start is not None else 0.0
        slack = 2 / float(rate) if rate else 0.1
        if self._last_time - start + slack < declared:
            self._post(BusWarning("source", f"{self.path}: video ends at "
                                  f"{self._last_time:.3f} s but the file declares {declared:.3f} s "
                                  f"(truncated?); kept the {self.frames_read} frames that decoded",
                                  self.frames_read))

    def _frame(self, native: av.VideoFrame) -> Frame:
        if native.format.name != self._working:
            native = native.reformat(format=self._working)
        depth = _depth(self._working)
        dtype = np.uint8 if depth <= 8 else np.dtype("<u2")
        planes, scales = [], []
        for plane in native.planes:
            row = plane.line_size // np.dtype(dtype).itemsize
            array = np.frombuffer(plane, dtype=dtype).reshape(plane.height, row)[:, : plane.width]
            planes.append(array)
            scales.append((plane.width / native.width, plane.height / native.height))
        if native.pts is not None and native.time_base:
            self._last_time = float(native.pts * native.time_base)
        frame = Frame(self.frames_read, native.pts, native.time_base,
                      Picture(planes, scales, native.width, native.height,
                              _black(self._working, self.streams.video.colour), depth))
        self.frames_read += 1
        return frame

    def close(self) -> None:
        self.container.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _passthrough(stream) -> PassthroughStream:
    return PassthroughStream(stream.index, stream.type, stream.codec_context.name, stream)


def _colour_of(frame: av.VideoFrame) -> Colour:
    """The frame's colour tags by FFmpeg's names (None where unspecified)."""
    return Colour(_RANGES.get(frame.color_range), _MATRICES.get(frame.colorspace),
                  _PRIMARIES.get(frame.color_primaries), _TRANSFERS.get(frame.color_trc))


def _black(fmt_name: str, colour: Colour) -> list[float]:
    """Each plane's sample value of black: 0 in RGB and full-range luma, 16 in limited-range
    luma, mid-scale in chroma (scaled to the bit depth)."""
    fmt = av.VideoFormat(fmt_name)
    planes = max(component.plane for component in fmt.components) + 1
    if fmt.is_rgb:
        return [0] * planes
    depth = _depth(fmt_name)
    full = fmt_name.startswith(("yuvj", "gray")) or colour.range == "pc"
    return [0 if full else 16 << (depth - 8)] + [128 << (depth - 8)] * (planes - 1)


class AvSource(Source):
    name = "av"
    description = "Decodes any file FFmpeg reads (mp4, mkv, avi, mov; h264, hevc, vp9, ...) with PyAV."
    properties = (
        Property("threads", int, 0, "decoder threads (0: as many as FFmpeg chooses)", minimum=0),
    )
    example = "stages:\n  source: {name: av, threads: 0}"

    def open(self, path: Path, video_only: bool = False) -> AvReader:
        return AvReader(Path(path), video_only, self.props["threads"], self.post)


class AvWriter:
    """An open output: one encoded video stream plus the input's other streams, copied (or
    audio transcoded where the container cannot hold it). Everything about the input comes from
    ``streams``: metadata, the video's description (size, timing, colour, aspect, field order)
    and the passthrough streams, whose ``template`` must be a PyAV stream to be copied (the av
    source's); ``passthrough`` takes PyAV packets and routes each by ``packet.stream_index``."""

    def __init__(self, path: Path, streams: InputStreams, props: dict, post):
        self._post = post
        self.props = props
        self.streams = streams
        self.path = path
        if streams.video.pix_fmt not in _PLANAR:
            raise MediaError(f"stages.sink: cannot encode pictures in '{streams.video.pix_fmt}' "
                             f"(planar formats only: {', '.join(sorted(_PLANAR))})")
        try:
            self._start(copy=True)
        except _HeaderRejected as rejected:
            # The muxer refused a stream copy (mp3 below 16 kHz in mp4, say): transcode instead.
            self._start(copy=False, why=rejected.reason)

    def _start(self, copy: bool, why: str = "") -> None:
        """Open the output, add every stream and write the header, so a refusal surfaces here."""
        props, path = self.props, self.path
        try:
            self.container = av.open(str(path), "w", format=props["container"])
        except (av.error.FFmpegError, ValueError) as error:
            raise MediaError(f"{path}: cannot create output ({_reason(error)})") from None
        if self.container.format.name in _KEEP_NEGATIVE_TS:
            self.container.options["avoid_negative_ts"] = "disabled"
        try:
            self.container.metadata.update(self.streams.metadata)
            self.video = self._add_video(self.streams.video)
            self._streams = {s.index: self._add_other(s, copy, why) for s in self.streams.others}
            self._write_header(copying=copy and any(isinstance(h, _Copy)
                                                    for h in self._streams.values()))
        except BaseException:
            self.container.close()
            raise

    def _write_header(self, copying: bool) -> None:
        try:
            self.video.codec_context.open()
        except av.error.FFmpegError as error:
            raise MediaError(f"stages.sink: encoder '{self.props['codec']}' refused its settings "
                             f"({_reason(error)}; see stages.sink.options and pix_fmt)") from None
        try:
            self.container.start_encoding()
        except av.error.FFmpegError as error:
            if copying:
                raise _HeaderRejected(_reason(error)) from None
            raise MediaError(f"{self.path}: {self.container.format.name} refused the streams "
                             f"({_reason(error)})") from None

    def _add_video(self, info: VideoStream):
        props = self.props
        codec_name = props["codec"]
        codec = av.codec.Codec(codec_name, "w")  # checked by AvSink.check
        if not _can_hold(self.container, codec):
            raise MediaError(f"stages.sink.codec: {self.container.format.name} cannot hold "
                             f"'{codec_name}' video (choose another codec or container)")
        stream = self.container.add_stream(codec_name, rate=info.fps or Fraction(25))
        stream.width, stream.height = info.width, info.height
        stream.pix_fmt = props["pix_fmt"] or _best_pix_fmt(info.pix_fmt, codec)
        stream.time_base = info.time_base
        stream.codec_context.time_base = info.time_base
        # FFmpeg's own default (frame and slice threading). PyAV's default, slice threading
        # alone, makes libx264 cut every frame into slices on sliced threads: a different,
        # slower encode than ffmpeg's with the same settings.
        stream.thread_type = "AUTO"
        options = _encoder_options(stream.codec_context, props)
        colour, self._conversion = _encoding(info.colour, info.pix_fmt, stream.pix_fmt)
        options.update(_describe(stream.codec_context, info, colour))
        stream.options = options
        if self.container.format.name in _NO_PTS_FORMATS and "bf" not in props["options"]:
            stream.codec_context.max_b_frames = 0  # reordered frames would lose their pts
        if props["bitrate"]:
            stream.bit_rate = _parse_bitrate(props["bitrate"])
        if info.rotation:
            stream.set_display_rotation(info.rotation)
        return stream

    def _add_other(self, other: PassthroughStream, copy: bool = True, why: str = ""):
        fmt = self.container.format.name
        template = other.template
        if not isinstance(template, av.stream.Stream):
            self._post(BusWarning("sink", f"{other.type} stream #{other.index} ({other.codec}) "
                                  "comes without a PyAV stream to copy: dropped"))
            return None
        if _can_hold(self.container, template.codec_context.codec) and \
                (copy or other.type != "audio"):
            stream = self.container.add_stream_from_template(template)
            stream.metadata.update(template.metadata)
            return _Copy(stream)
        if other.type == "audio":
            audio = _audio_encoder(self.container, self.props["audio_codec"])
            reason = f"{fmt} refused a copy: {why}" if why else f"cannot be stored in {fmt}"
            self._post(BusWarning("sink", f"audio stream #{other.index} ({other.codec}) "
                                  f"{reason}: transcoding to {audio}"))
            return _AudioTranscode(self.container, template, audio)
        self._post(BusWarning("sink", f"{other.type} stream #{other.index} ({other.codec}) "
                              f"cannot be stored in {fmt}: dropped"))
        return None

    def write(self, frame: Frame) -> None:
        native = self._native(frame)
        if native.format.name != self.video.pix_fmt:
            native = native.reformat(format=self.video.pix_fmt, **self._conversion)
        for packet in self.video.encode(native):
            self.container.mux(packet)

    def _native(self, frame: Frame) -> av.VideoFrame:
        """A new av.VideoFrame holding the picture, with its timing and the input's colour tags
        (which a conversion to the encoder's format reads)."""
        picture, info = frame.picture, self.streams.video
        native = av.VideoFrame(picture.width, picture.height, info.pix_fmt)
        for plane, array in zip(native.planes, picture.planes):
            row = plane.line_size // array.dtype.itemsize
            target = np.frombuffer(plane, dtype=array.dtype).reshape(plane.height, row)
            target[:, : plane.width] = array
        native.pts = frame.pts
        native.time_base = frame.time_base
        for attribute, value in _colour_values(info.colour).items():
            setattr(native, attribute, value)
        return native

    def passthrough(self, packet) -> None:
        handler = self._streams.get(packet.stream_index)
        if handler is not None:
            handler.write(packet)

    def close(self, complete: bool) -> None:
        try:
            if complete:
                for packet in self.video.encode(None):
                    self.container.mux(packet)
                for handler in self._streams.values():
                    if handler is not None:
                        handler.flush()
        finally:
            self.container.close()


class _HeaderRejected(Exception):
    """The muxer would not write a header with the streams copied as they are."""

    def __init__(self, reason: str):
        super().__init__(reason)
        self.reason = reason


class _Copy:
    def __init__(self, stream):
        self.stream = stream

    def write(self, packet) -> None:
        packet.stream = self.stream
        self.stream.container.mux(packet)

    def flush(self) -> None:
        pass


class _AudioTranscode:
    def __init__(self, container, source_stream, codec):
        ctx = source_stream.codec_context
        self.container = container
        # A layout of unspecified order ("2 channels", as avi gives) becomes the default one.
        layout = av.AudioLayout(f"{ctx.layout.nb_channels}c")
        self.stream = container.add_stream(codec, rate=ctx.sample_rate)
        self.stream.layout = layout
        formats = av.codec.Codec(codec, "w").audio_formats
        self.resampler = av.AudioResampler(format=formats[0].name if formats else "fltp",
                                           layout=layout, rate=ctx.sample_rate)

    def write(self, packet) -> None:
        for frame in packet.decode():
            for resampled in self.resampler.resample(frame):
                self._encode(resampled)

    def flush(self) -> None:
        for resampled in self.resampler.resample(None):
            self._encode(resampled)
        self._encode(None)

    def _encode(self, frame) -> None:
        for packet in self.stream.encode(frame):
            self.container.mux(packet)


class AvSink(Sink):
    name = "av"
    description = ("Encodes with PyAV (libx264 by default) and remuxes every other stream "
                   "untouched; output pts equal input pts.")
    properties = (
        Property("container", str, None, "container format (mp4, matroska, mov, ...); "
                 "null: from the output file's extension", nullable=True),
        Property("codec", str, "libx264", "video encoder"),
        Property("crf", int, None, "constant rate factor; null: 18 where the encoder has one",
                 minimum=0, maximum=63, nullable=True),
        Property("preset", str, None, "encoder preset (x264/x265: ultrafast ... veryslow); "
                 "null: medium where the encoder has presets", nullable=True),
        Property("bitrate", str, None, "target bitrate such as 4M or 800k (instead of crf)",
                 nullable=True),
        Property("pix_fmt", str, None, "output pixel format; null: the source's, or the "
                 "nearest the encoder supports", nullable=True),
        Property("options", dict, {}, "raw encoder options passed to FFmpeg, e.g. {tune: film}"),
        Property("audio_codec", str, "aac", "encoder for audio the container cannot hold as is"),
    )
    example = ("stages:\n  sink: {name: av, codec: libx264, crf: 18, preset: medium,\n"
               "         options: {tune: film}}")

    @classmethod
    def check(cls, props: dict, given: frozenset) -> None:
        """Everything about the encoder that can be known before any media is opened."""
        name = props["codec"]
        try:
            codec = av.codec.Codec(name, "w")
        except (av.error.FFmpegError, ValueError):
            raise ConfigError("stages.sink.codec", f"no encoder '{name}' in this FFmpeg") from None
        if codec.type != "video":
            raise ConfigError("stages.sink.codec", f"'{name}' is not a video encoder")
        formats = [f.name for f in codec.video_formats or ()]
        if props["pix_fmt"] and formats and props["pix_fmt"] not in formats:
            raise ConfigError("stages.sink.pix_fmt", f"'{name}' cannot encode "
                              f"'{props['pix_fmt']}' (it can: {', '.join(formats)})")
        if props["container"] and props["container"] not in av.formats_available:
            raise ConfigError("stages.sink.container", f"no muxer '{props['container']}' in "
                              "this FFmpeg")
        if props["bitrate"]:
            if props["crf"] is not None:
                raise ConfigError("stages.sink.bitrate", "cannot be combined with crf; set one")
            _parse_bitrate(props["bitrate"])
        _encoder_options(av.codec.CodecContext.create(name, "w"), props)

    def open(self, path: Path, streams: InputStreams) -> AvWriter:
        return AvWriter(Path(path), streams, self.props, self.post)


def _encoding(colour: Colour, picture_fmt: str, encoded_fmt: str) -> tuple[Colour, dict]:
    """How the encoded video is to be shown, and the reformat arguments that make the pictures
    so: the input's colour, except that RGB pictures an encoder takes only as YUV become BT.709
    limited-range YUV, YUV encoded as RGB is full-range RGB, and yuvj formats are full range."""
    rgb_in, rgb_out = (av.VideoFormat(name).is_rgb for name in (picture_fmt, encoded_fmt))
    if rgb_out and not rgb_in:
        return replace(colour, range="pc", matrix="gbr"), {}
    target = replace(colour, range="tv", matrix="bt709") if rgb_in and not rgb_out else colour
    if encoded_fmt.startswith("yuvj"):
        target = replace(target, range="pc")
    conversion = {}
    if target.matrix != colour.matrix:
        conversion["dst_colorspace"] = Colorspace.ITU709
    if target.range != colour.range:
        conversion["dst_color_range"] = ColorRange.JPEG if target.range == "pc" else \
            ColorRange.MPEG
    return target, conversion


def _colour_values(colour: Colour) -> dict:
    """The colour tags as PyAV's frame and codec-context attributes take them (FFmpeg's values)."""
    tags = {"color_range": (_RANGES, colour.range), "colorspace": (_MATRICES, colour.matrix),
            "color_primaries": (_PRIMARIES, colour.primaries),
            "color_trc": (_TRANSFERS, colour.transfer)}
    values = {}
    for attribute, (names, name) in tags.items():
        if name is not None:
            values[attribute] = _value_of(names, name, attribute)
    return values


def _value_of(names: dict, name: str, what: str) -> int:
    for value, known in names.items():
        if known == name:
            return value
    raise MediaError(f"stages.sink: the source's {what} '{name}' is not one FFmpeg names "
                     f"({', '.join(names.values())})")


def _describe(ctx, info: VideoStream, colour: Colour) -> dict:
    """Tag the encoder with how the pictures are to be shown (colour, sample aspect ratio, field
    order); return the encoder options for what PyAV has no attribute for (chroma location)."""
    for attribute, value in _colour_values(colour).items():
        setattr(ctx, attribute, value)
    if info.pixel_aspect != 1:
        ctx.sample_aspect_ratio = info.pixel_aspect
    if info.field_order is not None:
        ctx.field_order = _value_of(_FIELD_ORDERS, info.field_order, "field_order")
    if colour.chroma_location is None:
        return {}
    if colour.chroma_location not in _CHROMA_LOCATIONS:
        raise MediaError(f"stages.sink: the source's chroma location '{colour.chroma_location}' "
                         f"is not one FFmpeg names ({', '.join(_CHROMA_LOCATIONS)})")
    return {"chroma_sample_location": colour.chroma_location}


def _can_hold(container, codec: av.Codec) -> bool:
    """Whether the output container can store ``codec``'s streams (decoder and encoder names
    differ, e.g. srt and subrip, so codecs are compared by id)."""
    return codec.id in _held_codec_ids(container.format.name, frozenset(container.supported_codecs))


@functools.lru_cache(maxsize=None)
def _held_codec_ids(format_name: str, names: frozenset) -> frozenset:
    held = set()
    for name in names:
        for mode in ("r", "w"):
            try:
                held.add(av.Codec(name, mode).id)
                break
            except (av.error.FFmpegError, ValueError):
                continue
    return frozenset(held)


_AUDIO_FALLBACKS = ("aac", "libopus", "libvorbis", "libmp3lame", "flac", "pcm_s16le")


def _audio_encoder(container, wanted: str) -> str:
    """``wanted`` if the container holds it, else the first usual encoder it does (webm: opus)."""
    for name in (wanted, *_AUDIO_FALLBACKS):
        try:
            codec = av.Codec(name, "w")
        except (av.error.FFmpegError, ValueError):
            continue
        if _can_hold(container, codec):
            return name
    raise MediaError(f"stages.sink.audio_codec: {container.format.name} holds none of "
                     f"{', '.join((wanted, *_AUDIO_FALLBACKS))}")


def _best_pix_fmt(source: str, codec: av.Codec) -> str:
    """The source's format if the encoder takes it, else one of equal depth and subsampling."""
    supported = [f.name for f in codec.video_formats or ()]
    if not supported or source in supported:
        return source
    fmt = av.VideoFormat(source)
    depth = max(c.bits for c in fmt.components)
    for candidate in supported:
        cand = av.VideoFormat(candidate)
        if max(c.bits for c in cand.components) == depth and not cand.is_rgb and \
                len(cand.components) == len(fmt.components):
            return candidate
    return "yuv420p" if "yuv420p" in supported else supported[0]


def _encoder_options(ctx, props: dict) -> dict:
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


def _parse_bitrate(text: str) -> int:
    units = {"k": 1_000, "m": 1_000_000, "g": 1_000_000_000}
    try:
        scale = units.get(text[-1].lower(), 1)
        return int(float(text[:-1] if text[-1].lower() in units else text) * scale)
    except (ValueError, IndexError):
        raise ConfigError("stages.sink.bitrate",
                          f"expected a number such as 4M or 800k, got '{text}'") from None


def _reason(error: Exception) -> str:
    return getattr(error, "strerror", None) or str(error)


@hookimpl
def stabflow_register_stages(registry):
    registry.register(AvSource)
    registry.register(AvSink)
