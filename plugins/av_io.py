"""PyAV source and sink: decode anything FFmpeg reads, encode with the user's settings, and
carry every other stream and all timing through untouched.

Following PyAV's own examples: ``av.open`` as a context, ``thread_type = "AUTO"``, packets of
non-video streams remuxed as they are, pts and time base handed to the encoder, encoder flushed.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

import av
import numpy as np

from stabflow import Frame, Picture, Property, Sink, Source, hookimpl
from stabflow.bus import Warning as BusWarning
from stabflow.errors import ConfigError, MediaError

# Planar formats warped as they are; anything else is converted to the entry it maps to.
_PLANAR = {"yuv420p", "yuvj420p", "yuv422p", "yuvj422p", "yuv444p", "yuvj444p", "gray",
           "yuv420p10le", "yuv422p10le", "yuv444p10le", "yuv420p12le", "yuv422p12le",
           "yuv444p12le", "gray10le", "gray12le", "gray16le", "yuv444p16le"}


# Containers whose muxer would shift every stream so that the first packet (often an audio
# priming packet before 0, as mp4 demuxes AAC) starts at 0; they store negative times as they are.
_KEEP_NEGATIVE_TS = {"matroska", "webm"}

# Containers that store no presentation timestamps: the encoder must not reorder frames.
_NO_PTS_FORMATS = {"avi"}


def _working_format(fmt: av.VideoFormat) -> str:
    if fmt.name in _PLANAR:
        return fmt.name
    depth = max(component.bits for component in fmt.components)
    if len(fmt.components) <= 2:  # grey, grey + alpha
        return "gray" if depth <= 8 else "gray16le"
    return "yuv444p" if depth <= 8 else "yuv444p16le"


def _depth(fmt_name: str) -> int:
    return max(c.bits for c in av.VideoFormat(fmt_name).components)


@dataclass
class VideoInfo:
    """What the runner and sink need to know about the input's video stream."""

    width: int
    height: int
    pix_fmt: str
    frame_rate: Fraction | None
    time_base: Fraction
    frames: int | None  # from the container when it says, else estimated from the duration
    duration: float | None
    rotation: int  # display rotation (degrees counter-clockwise) to carry to the output


class AvReader:
    """An open input. Iterating yields :class:`Frame` s and, unless ``video_only``, the packets of
    the other streams, in demux order. Stops with a bus warning at undecodable data."""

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
        path = self.path
        self.video = self.container.streams.video[0]
        self.video.thread_type = "AUTO"
        self.video.codec_context.thread_count = threads
        self.others = [] if video_only else [
            s for s in self.container.streams if s.index != self.video.index
            and s.type in ("audio", "subtitle")]
        self.info = self._describe()
        self.frames_read = 0
        self._last_time = None
        # Decode up to the first picture now: it carries the display rotation the sink needs
        # before writing its header, and a file with no decodable picture fails before any output.
        self._items = self._demux()
        self._primed = []
        for item in self._items:
            self._primed.append(item)
            if isinstance(item, Frame):
                self.info.rotation = int(item.native.rotation or 0)
                self.info.pix_fmt = item.native.format.name  # the decoder's guess may differ
                break
        else:
            raise MediaError(f"{path}: no video frame could be decoded")

    def _describe(self) -> VideoInfo:
        stream, ctx = self.video, self.video.codec_context
        if not ctx.width or not ctx.height or ctx.format is None:
            raise MediaError(f"{self.path}: video stream has no decodable picture")
        rate = stream.average_rate or stream.guessed_rate
        duration = None
        if stream.duration is not None and stream.time_base:
            duration = float(stream.duration * stream.time_base)
        elif self.container.duration:
            duration = self.container.duration / av.time_base
        frames = stream.frames or (round(duration * rate) if duration and rate else None)
        return VideoInfo(ctx.width, ctx.height, ctx.format.name,
                         Fraction(rate) if rate else None, stream.time_base, frames or None,
                         duration, rotation=0)

    def __iter__(self):
        yield from self._primed
        self._primed = []
        yield from self._items

    def _demux(self):
        streams = [self.video, *self.others]
        try:
            for packet in self.container.demux(*streams):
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
                for native in decoded:
                    yield self._frame(native)
        except av.error.FFmpegError as error:
            self._post(BusWarning("source", f"{self.path}: stopped reading at frame "
                                  f"{self.frames_read}: {_reason(error)}", self.frames_read))
            yield from self._drain()
            return
        self._check_complete()

    def _drain(self):
        """The pictures still inside the decoder after a read error (reordering delay)."""
        try:
            for native in self.video.decode(None):
                yield self._frame(native)
        except av.error.FFmpegError:
            pass

    def _check_complete(self) -> None:
        """Warn when the video ends well before the container says it does (a cut file whose
        demuxer just hits the end, as Matroska's does)."""
        declared, rate = self.info.duration, self.info.frame_rate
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
        working = _working_format(native.format)
        if working != native.format.name:
            native = native.reformat(format=working)
        depth = _depth(working)
        dtype = np.uint8 if depth <= 8 else np.dtype("<u2")
        planes, scales = [], []
        for plane in native.planes:
            row = plane.line_size // np.dtype(dtype).itemsize
            array = np.frombuffer(plane, dtype=dtype).reshape(plane.height, row)[:, : plane.width]
            planes.append(array)
            scales.append((plane.width / native.width, plane.height / native.height))
        full_range = working.startswith("yuvj") or working.startswith("gray") or \
            native.color_range == 2
        luma_black = 0 if full_range else 16 << (depth - 8)
        black = [luma_black] + [128 << (depth - 8)] * (len(planes) - 1)
        if native.pts is not None and native.time_base:
            self._last_time = float(native.pts * native.time_base)
        frame = Frame(self.frames_read, native.pts, native.time_base,
                      Picture(planes, scales, native.width, native.height, black, depth), native)
        self.frames_read += 1
        return frame

    def close(self) -> None:
        self.container.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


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
    """An open output: one encoded video stream plus the input's other streams."""

    def __init__(self, path: Path, reader: AvReader, props: dict, post):
        self._post = post
        self.props = props
        self.reader = reader
        self.path = path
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
            self.container.metadata.update(self.reader.container.metadata)
            self.video = self._add_video(self.reader.info)
            self._streams = {s.index: self._add_other(s, copy, why) for s in self.reader.others}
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

    def _add_video(self, info: VideoInfo):
        props = self.props
        codec_name = props["codec"]
        codec = av.codec.Codec(codec_name, "w")  # checked by AvSink.check
        if not _can_hold(self.container, codec):
            raise MediaError(f"stages.sink.codec: {self.container.format.name} cannot hold "
                             f"'{codec_name}' video (choose another codec or container)")
        stream = self.container.add_stream(codec_name, rate=info.frame_rate or Fraction(25))
        stream.width, stream.height = info.width, info.height
        stream.pix_fmt = props["pix_fmt"] or _best_pix_fmt(info.pix_fmt, codec)
        stream.time_base = info.time_base
        stream.codec_context.time_base = info.time_base
        # FFmpeg's own default (frame and slice threading). PyAV's default, slice threading
        # alone, makes libx264 cut every frame into slices on sliced threads: a different,
        # slower encode than ffmpeg's with the same settings.
        stream.thread_type = "AUTO"
        options = _encoder_options(stream.codec_context, props)
        stream.options = options
        if self.container.format.name in _NO_PTS_FORMATS and "bf" not in props["options"]:
            stream.codec_context.max_b_frames = 0  # reordered frames would lose their pts
        if props["bitrate"]:
            stream.bit_rate = _parse_bitrate(props["bitrate"])
        if info.rotation:
            stream.set_display_rotation(info.rotation)
        return stream

    def _add_other(self, source_stream, copy: bool = True, why: str = ""):
        name = source_stream.codec_context.name
        fmt = self.container.format.name
        if _can_hold(self.container, source_stream.codec_context.codec) and \
                (copy or source_stream.type != "audio"):
            stream = self.container.add_stream_from_template(source_stream)
            stream.metadata.update(source_stream.metadata)
            return _Copy(stream)
        if source_stream.type == "audio":
            audio = _audio_encoder(self.container, self.props["audio_codec"])
            reason = f"{fmt} refused a copy: {why}" if why else f"cannot be stored in {fmt}"
            self._post(BusWarning("sink", f"audio stream #{source_stream.index} ({name}) "
                                  f"{reason}: transcoding to {audio}"))
            return _AudioTranscode(self.container, source_stream, audio)
        self._post(BusWarning("sink", f"{source_stream.type} stream #{source_stream.index} "
                              f"({name}) cannot be stored in {self.container.format.name}: "
                              "dropped"))
        return None

    def write(self, frame: Frame) -> None:
        native = _to_native(frame)
        if native.format.name != self.video.pix_fmt:
            native = native.reformat(format=self.video.pix_fmt)
        for packet in self.video.encode(native):
            self.container.mux(packet)

    def passthrough(self, packet) -> None:
        handler = self._streams.get(packet.stream.index)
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

    def open(self, path: Path, reader: AvReader) -> AvWriter:
        return AvWriter(Path(path), reader, self.props, self.post)


def _to_native(frame: Frame) -> av.VideoFrame:
    """A new av.VideoFrame holding the picture, with the input's timing and colour tags."""
    picture, source = frame.picture, frame.native
    fmt = source.format.name if source is not None else "yuv420p"
    fmt = _working_format(av.VideoFormat(fmt))
    native = av.VideoFrame(picture.width, picture.height, fmt)
    for plane, array in zip(native.planes, picture.planes):
        row = plane.line_size // array.dtype.itemsize
        target = np.frombuffer(plane, dtype=array.dtype).reshape(plane.height, row)
        target[:, : plane.width] = array
    native.pts = frame.pts
    native.time_base = frame.time_base
    if source is not None:
        for tag in ("color_range", "colorspace", "color_primaries", "color_trc"):
            try:
                setattr(native, tag, getattr(source, tag))
            except (AttributeError, ValueError):
                pass
    return native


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
