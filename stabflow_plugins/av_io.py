"""PyAV source and sink: decode anything FFmpeg reads, encode with the user's settings, and
carry every other stream and all timing through untouched.

Following PyAV's own examples: ``av.open`` as a context, ``thread_type = "AUTO"``, packets of
non-video streams remuxed as they are, pts and time base handed to the encoder, encoder flushed.
"""

from __future__ import annotations

import contextlib
import functools
import io
import itertools
import re
from dataclasses import dataclass, replace
from fractions import Fraction
from pathlib import Path

import av
import av.logging
import numpy as np
from av.video.reformatter import ColorRange, Colorspace

from stabflow import (Colour, Frame, InputStreams, PassthroughStream, Picture, Property, Sink,
                      Source, VideoStream, hookimpl)
from stabflow.bus import Warning as BusWarning
from stabflow.errors import ConfigError, MediaError
from stabflow.files import target_of

# Planar formats warped as they are; any other is converted to the nearest of them.
_PLANAR = ("yuv420p", "yuvj420p", "yuv422p", "yuvj422p", "yuv444p", "yuvj444p", "yuv420p10le",
           "yuv422p10le", "yuv444p10le", "yuv420p12le", "yuv422p12le", "yuv444p12le",
           "yuv444p16le", "gray", "gray10le", "gray12le", "gray16le", "gbrp", "gbrp10le",
           "gbrp12le", "gbrp16le")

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
_CHROMA_LOCATIONS = {1: "left", 2: "center", 3: "topleft", 4: "top", 5: "bottomleft",
                     6: "bottom"}
_FIELD_ORDERS = {1: "progressive", 2: "tt", 3: "bb", 4: "tb", 5: "bt"}

# Seconds a container's duration may exceed its streams' last packets by: audio encoders'
# priming and padding (AAC: up to 2048 samples, a quarter second at 8 kHz).
_PRIMING = 0.3

# A jump in a stream's timestamps that a container which may have them (MPEG-TS: segments
# joined with cat, a broadcast's splices) is read across, as ffmpeg's dts_delta_threshold: any
# jump of more than this, or back by more than a tenth of a second.
_DISCONTINUITY = 10.0

# Options that keep a probe of an encoder quiet where it logs by itself, not through FFmpeg's
# log (x265 prints its banner to stderr each time it opens).
_QUIET_PROBES = {"libx265": ("x265-params", "log-level=none")}

# Encoders whose time base denominator is limited: MPEG-4 part 2 codes it in 16 bits.
_TIME_BASE_DENOMINATORS = {"mpeg4": (1 << 16) - 1}


def _working_format(fmt: av.VideoFormat) -> str:
    """The planar format pictures are warped in: the decoder's own when planar, else the
    nearest planar one of the same kind that loses nothing (nv12 -> yuv420p, rgb24 -> gbrp,
    p010le -> yuv420p10le), so no colour conversion is made."""
    if fmt.name in _PLANAR:
        return fmt.name
    kind, subsampling, depth = _kind(fmt), _subsampling(fmt), _depth(fmt.name)

    def cost(name: str) -> tuple:
        other = _subsampling(av.VideoFormat(name))
        coarser = other[0] > subsampling[0] or other[1] > subsampling[1]
        return coarser, _depth(name) < depth, other != subsampling, _depth(name)

    return min((name for name in _PLANAR if _kind(av.VideoFormat(name)) == kind
                and not name.startswith("yuvj")), key=cost)


def _best_pix_fmt(source: str, codec: av.Codec) -> str:
    """The pictures' format if the encoder takes it, else the nearest it does: of the same kind
    (RGB, grey, YUV) first, then of no lower depth, then of the same chroma subsampling."""
    supported = [f.name for f in codec.video_formats or ()]
    if not supported or source in supported:
        return source
    fmt = av.VideoFormat(source)
    kind, subsampling, depth = _kind(fmt), _subsampling(fmt), _depth(source)

    def cost(name: str) -> tuple:
        other = av.VideoFormat(name)
        return (_kind(other) != kind, _depth(name) < depth,
                kind != "grey" and _subsampling(other) != subsampling, abs(_depth(name) - depth),
                len(other.components) != len(fmt.components))

    return min(supported, key=cost)


def _kind(fmt: av.VideoFormat) -> str:
    if fmt.is_rgb or fmt.has_palette:
        return "RGB"
    return "grey" if len(fmt.components) <= 2 else "YUV"


def _subsampling(fmt: av.VideoFormat) -> tuple[int, int]:
    """Luma samples per chroma sample across and down ((1, 1) without chroma)."""
    return 64 // fmt.chroma_width(64), 64 // fmt.chroma_height(64)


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
        ctx = self.video.codec_context
        if ctx is None or not ctx.width or not ctx.height or ctx.format is None:
            raise MediaError(f"{self.path}: video stream has no decodable picture")
        self.video.thread_type = "AUTO"
        ctx.thread_count = threads
        others = [s for s in self.container.streams if s.index != self.video.index
                  and s.type in ("audio", "subtitle") and self._known(s)]
        self.frames_read = 0
        self._first_time = self._last_time = None
        self._others_end = 0.0  # where the other streams' packets end, seconds
        self._shifted = 0.0  # seconds a joined file's timestamps were moved by (_Joined)
        # Decode up to the first picture now: it carries the display rotation, the decoder's
        # pixel format and the colour tags the sink needs before writing its header, and a file
        # with no decodable picture fails before any output.
        self._items = self._demux(others, passing=not video_only)
        self._primed = []
        for item in self._items:
            self._primed.append(item)
            if isinstance(item, av.VideoFrame):
                break
        else:
            raise MediaError(f"{self.path}: no video frame could be decoded")
        self._working = _working_format(item.format)
        passed = () if video_only else tuple(map(_passthrough, others))
        self.streams = InputStreams(self._describe(item), passed, dict(self.container.metadata))
        self._black = _black(self._working, self.streams.video.colour)

    def _known(self, stream) -> bool:
        """Whether FFmpeg knows the stream's codec (damaged headers can name none)."""
        if stream.codec_context is not None:
            return True
        self._post(BusWarning("source", f"{self.path}: {stream.type} stream #{stream.index} has "
                              "no codec FFmpeg knows: dropped"))
        return False

    def _describe(self, first: av.VideoFrame) -> VideoStream:
        stream = self.video
        rate = stream.average_rate or stream.guessed_rate
        duration = _stream_duration(stream)
        if duration is None and self.container.duration:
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
            if not isinstance(item, av.VideoFrame):
                yield item
            elif self._in_order(item):
                yield self._frame(item)

    def _in_order(self, native: av.VideoFrame) -> bool:
        """Whether the picture comes after the last one; damaged data can make a decoder
        return one late, which no encoder takes: it is dropped, with a warning."""
        if native.pts is None or self._last_time is None or \
                float(native.pts * native.time_base) > self._last_time:
            return True
        self._post(BusWarning("source", f"{self.path}: dropped a picture decoded out of order "
                              f"after frame {self.frames_read} (damaged data?)",
                              self.frames_read))
        return False

    def _demux(self, others, passing: bool):
        """Decoded video frames (PyAV's) and, if ``passing``, the packets of the other streams,
        in demux order. The other streams are read either way: where they end tells a cut file
        from one whose audio outlasts its video."""
        joined = _Joined.of(self.container, self.path, self._post)
        try:
            for packet in self.container.demux(self.video, *others):
                if joined is not None:
                    joined.shift(packet)
                if packet.stream.index != self.video.index:
                    if packet.pts is not None and packet.time_base:
                        end = (packet.pts + (packet.duration or 0)) * packet.time_base
                        self._others_end = max(self._others_end, float(end))
                    if packet.size and passing:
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
        self._shifted = joined.offset if joined is not None else 0.0
        self._check_complete()

    def _drain(self):
        """The pictures still inside the decoder after a read error (reordering delay)."""
        try:
            yield from self.video.decode(None)
        except av.error.FFmpegError:
            pass

    def _check_complete(self) -> None:
        """Warn when the video ends well before the file says it does: before the video
        stream's declared duration, or its frame count at the nominal rate (an AVI header still
        counts the frames a cut file had, while FFmpeg takes the duration from what is left),
        or the streams together end before the container's duration (a cut Matroska file,
        whose demuxer just hits the end). Two frame steps of slack, and for the container's
        duration :data:`_PRIMING` more (it may count audio priming and padding)."""
        if self._last_time is None:
            return
        stream, video = self.video, self.streams.video
        step = video.seconds_per_frame
        if self.frames_read > 1:
            step = max(step, (self._last_time - self._first_time) / (self.frames_read - 1))
        last, others_end = self._last_time - self._shifted, self._others_end - self._shifted
        start = _seconds(stream.start_time, stream.time_base)
        video_end = last + 2 * step - start
        declared = float(stream.frames / video.fps) if stream.frames and video.fps else 0.0
        declared = max(declared, _stream_duration(stream) or 0.0)
        file_end = max(last + 2 * step, others_end) + _PRIMING - _seconds(
            self.container.start_time, Fraction(1, av.time_base))
        file_declared = (self.container.duration or 0) / av.time_base
        if video_end < declared or file_end < file_declared:
            self._post(BusWarning("source", f"{self.path}: video ends at "
                                  f"{last + step - start:.3f} s but the file declares "
                                  f"{max(declared, file_declared):.3f} s (truncated?); kept the "
                                  f"{self.frames_read} frames that decoded", self.frames_read))

    def _frame(self, native: av.VideoFrame) -> Frame:
        if native.format.name != self._working:
            native = native.reformat(format=self._working)
        depth = _depth(self._working)
        dtype = np.dtype(np.uint8 if depth <= 8 else "<u2")
        planes, scales = [], []
        for plane in native.planes:
            row = plane.line_size // dtype.itemsize
            array = np.frombuffer(plane, dtype=dtype).reshape(plane.height, row)[:, : plane.width]
            planes.append(array)
            scales.append((plane.width / native.width, plane.height / native.height))
        if native.pts is not None and native.time_base:
            self._last_time = float(native.pts * native.time_base)
            if self._first_time is None:
                self._first_time = self._last_time
        frame = Frame(self.frames_read, native.pts, native.time_base,
                      Picture(planes, scales, native.width, native.height, list(self._black),
                              depth))
        self.frames_read += 1
        return frame

    def close(self) -> None:
        self.container.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _stream_duration(stream) -> float | None:
    """The stream's own duration in seconds: the container's for it, or the DURATION tag
    Matroska muxers write per track; None where neither says."""
    if stream.duration is not None and stream.time_base:
        return float(stream.duration * stream.time_base)
    tag = re.fullmatch(r"(\d+):(\d+):(\d+(?:\.\d*)?)", stream.metadata.get("DURATION", ""))
    return (int(tag[1]) * 60 + int(tag[2])) * 60 + float(tag[3]) if tag else None


class _Joined:
    """Timestamps read across the discontinuities of a container that may have them (MPEG-TS
    files joined with cat restart their clock), as ffmpeg does: when a packet's dts jumps from
    where its stream's next one was due, every later packet of every stream is shifted by the
    jump. Each stream finds the join on its own (the first to cross it sets the shift, the
    others add what they still lack), so every stream stays in order."""

    def __init__(self, path: Path, post):
        self.path, self._post = path, post
        self.offset = 0.0  # seconds added to every timestamp read
        self._join = None  # where the last join was found, seconds: the others find it near
        self._next: dict[int, float] = {}  # stream index -> its next dts due, seconds
        self._read: dict[int, float] = {}  # stream index -> its last dts as read, seconds
        self._step: dict[int, float] = {}  # stream index -> its shortest step forward, s

    @classmethod
    def of(cls, container, path: Path, post) -> "_Joined | None":
        if not container.format.flags & av.format.Flags.ts_discont.value:
            return None
        return cls(path, post)

    def shift(self, packet: av.Packet) -> None:
        if packet.dts is None or not packet.time_base:
            return
        base, index = packet.time_base, packet.stream.index
        read = float(packet.dts * base)
        if read > self._read.get(index, read):
            step = read - self._read[index]
            self._step[index] = min(step, self._step.get(index, step))
        self._read[index] = read
        dts = read + self.offset
        # Only a continuous stream tells a join: subtitles come when there is something to say.
        due = self._next.get(index) if packet.stream.type in ("video", "audio") else None
        if due is not None and (abs(dts - due) > _DISCONTINUITY or dts < due - 0.1):
            if self._join is None or abs(due - self._join) > 1.0:
                self._post(BusWarning("source", f"{self.path}: its timestamps jump by "
                                      f"{dts - due:+.3f} s at {due:.3f} s; read on as one "
                                      "timeline"))
                self._join = due
            self.offset += due - dts
            dts = due
        if self.offset:
            ticks = round(self.offset / base)
            packet.dts += ticks
            if packet.pts is not None:
                packet.pts += ticks
        # How long the packet lasts: its duration, else (MPEG-TS leaves a video packet's 0)
        # the stream's shortest step forward as read (no shift changes it, no gap in the
        # stream lengthens it, so a stream read in order is never taken for one jumping back).
        length = float(packet.duration * base) if packet.duration else \
            self._step.get(index, 0.0)
        self._next[index] = dts + length


def _seconds(time, time_base) -> float:
    return float(time * time_base) if time is not None else 0.0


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


@dataclass(frozen=True)
class _Encoding:
    """What the encoder is given: the size (the pictures', unless padded or cropped to suit it),
    pixel format, colour description and time base, and the reformat arguments that turn the
    pictures into that format and colour."""

    width: int
    height: int
    pix_fmt: str
    colour: Colour
    conversion: dict
    time_base: Fraction


class AvWriter:
    """An open output: one encoded video stream plus the input's other streams, copied (or
    audio transcoded where the container cannot hold it). Everything about the input comes from
    ``streams``: metadata, the video's description (size, timing, colour, aspect, field order)
    and the passthrough streams, whose ``template`` must be a PyAV stream to be copied (the av
    source's); ``passthrough`` takes PyAV packets and routes each by ``packet.stream_index``.

    Settings the encoder refuses for these pictures are adapted once, as FFmpeg's format
    negotiation would (see :func:`_negotiate`): a size its chroma subsampling cannot hold is
    padded or cropped (``odd_size``), with a warning; full range for an encoder taking no other.
    """

    def __init__(self, path: Path, streams: InputStreams, props: dict, post):
        self._post = post
        self.props = props
        self.streams = streams
        self.path = path
        self.target = target_of(path)  # the runner writes a temporary file
        info = streams.video
        if info.pix_fmt not in _PLANAR:
            raise MediaError(f"stages.sink: cannot encode pictures in '{info.pix_fmt}' "
                             f"(planar formats only: {', '.join(sorted(_PLANAR))})")
        codec = av.codec.Codec(props["codec"], "w")  # checked by AvSink.check
        self.encoding = _first_encoding(info, codec, props)
        self._tags = _colour_values(info.colour)  # the pictures' own
        if _kind(av.VideoFormat(info.pix_fmt)) == "RGB" != \
                _kind(av.VideoFormat(self.encoding.pix_fmt)) and not props["pix_fmt"]:
            levels = "full" if self.encoding.colour.range == "pc" else "limited"
            post(BusWarning("sink", f"{info.pix_fmt} input: encoder '{codec.name}' takes no RGB; "
                            f"converted to {self.encoding.pix_fmt} (BT.709, {levels} range). To "
                            "keep RGB set stages.sink.codec to libx264rgb or libx265"))
        try:
            self._open()
        except _EncoderRefused as refused:
            self.encoding = _negotiate(codec, info, self.encoding, props, refused.reason)
            self._say_resized(info)
            self._open()

    def _open(self) -> None:
        try:
            self._start(copy=True)
        except _HeaderRejected as rejected:
            # The muxer refused a stream copy (mp3 below 16 kHz in mp4, say): transcode instead.
            self._start(copy=False, why=rejected.reason)

    def _say_resized(self, info: VideoStream) -> None:
        size = (self.encoding.width, self.encoding.height)
        if size != (info.width, info.height):
            done = "padded" if self.props["odd_size"] == "pad" else "cropped"
            needs = _size_rule(av.VideoFormat(self.encoding.pix_fmt))
            self._post(BusWarning("sink", f"{info.width}x{info.height}: {self.encoding.pix_fmt} "
                                  f"needs {needs}; {done} to {size[0]}x{size[1]}"))

    def _start(self, copy: bool, why: str = "") -> None:
        """Open the output, add every stream and write the header, so a refusal surfaces here."""
        try:
            self.container = av.open(str(self.path), "w", format=self.props["container"])
        except ValueError:  # FFmpeg knows no muxer by the file's extension
            suffix = self.target.suffix
            raise MediaError(f"output '{self.target}': no container for "
                             f"{f'extension {suffix}' if suffix else 'a name without extension'}"
                             " (set stages.sink.container)") from None
        except av.error.FFmpegError as error:
            raise MediaError(f"{self.target}: cannot create output ({_reason(error)})") from None
        # The same input and settings make the same bytes: without it some muxers write a
        # random id or the time of writing (Matroska's SegmentUID, MXF's UMIDs).
        self.container.options["fflags"] = "+bitexact"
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
        with _ffmpeg_errors() as reason:
            try:
                self.video.codec_context.open()
            except av.error.FFmpegError as error:
                raise _EncoderRefused(reason(error)) from None
        try:
            self.container.start_encoding()
        except av.error.FFmpegError as error:
            if copying:
                raise _HeaderRejected(_reason(error)) from None
            raise MediaError(f"{self.target}: {self.container.format.name} refused the streams "
                             f"({_reason(error)})") from None

    def _add_video(self, info: VideoStream):
        props, fmt = self.props, self.container.format.name
        codec_name = props["codec"]
        if not _can_hold(fmt, av.codec.Codec(codec_name, "w")):
            raise MediaError(f"stages.sink.codec: {fmt} cannot hold '{codec_name}' video "
                             "(choose another codec or container)")
        stream = self.container.add_stream(codec_name, rate=info.fps or Fraction(25))
        _configure(stream.codec_context, self.encoding, info, props)
        stream.time_base = self.encoding.time_base
        # FFmpeg's own default (frame and slice threading). PyAV's default, slice threading
        # alone, makes libx264 cut every frame into slices on sliced threads: a different,
        # slower encode than ffmpeg's with the same settings.
        stream.thread_type = "AUTO"
        if props["threads"]:
            stream.codec_context.thread_count = props["threads"]
        if fmt in _NO_PTS_FORMATS and "bf" not in props["options"]:
            stream.codec_context.max_b_frames = 0  # reordered frames would lose their pts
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
        if _can_hold(fmt, template.codec_context.codec) and (copy or other.type != "audio"):
            stream = self.container.add_stream_from_template(template)
            stream.metadata.update(template.metadata)
            return _Copy(stream, f"{other.type} stream #{other.index} ({other.codec})",
                         self._post)
        if other.type == "audio":
            audio = _audio_encoder(fmt, self.props["audio_codec"])
            reason = f"{fmt} refused a copy: {why}" if why else f"cannot be stored in {fmt}"
            self._post(BusWarning("sink", f"audio stream #{other.index} ({other.codec}) "
                                  f"{reason}: transcoding to {audio}"))
            return _AudioTranscode(self.container, template, audio)
        self._post(BusWarning("sink", f"{other.type} stream #{other.index} ({other.codec}) "
                              f"cannot be stored in {fmt}: dropped"))
        return None

    def write(self, frame: Frame) -> None:
        native = self._native(frame)
        if native.format.name != self.encoding.pix_fmt or self.encoding.conversion:
            native = native.reformat(format=self.encoding.pix_fmt, **self.encoding.conversion)
        for packet in self.video.encode(native):
            self.container.mux(packet)

    def _native(self, frame: Frame) -> av.VideoFrame:
        """A new av.VideoFrame of the encoder's size holding the picture (padded or cropped to
        it), with its timing and the input's colour tags (which a conversion reads)."""
        encoding = self.encoding
        native = av.VideoFrame(encoding.width, encoding.height, self.streams.video.pix_fmt)
        for plane, array in zip(native.planes, frame.picture.planes):
            row = plane.line_size // array.dtype.itemsize
            target = np.frombuffer(plane, dtype=array.dtype).reshape(plane.height, row)
            target[:, : plane.width] = _fit(array, plane.height, plane.width)
        native.pts = frame.pts
        native.time_base = frame.time_base
        for attribute, value in self._tags.items():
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


class _Refused(Exception):
    """FFmpeg refused the output as it was set up; ``reason`` says why."""

    def __init__(self, reason: str):
        super().__init__(reason)
        self.reason = reason


class _EncoderRefused(_Refused):
    """The encoder would not open with the settings chosen for the input."""


class _HeaderRejected(_Refused):
    """The muxer would not write a header with the streams copied as they are."""


class _Copy:
    """Copies a stream packet for packet. A packet the muxer refuses (its timestamps damaged
    out of order, say) is dropped; the stream's warning counts them at the end."""

    def __init__(self, stream, name: str, post):
        self.stream, self.name, self._post = stream, name, post
        self.refused, self.reason = 0, ""

    def write(self, packet) -> None:
        packet.stream = self.stream
        try:
            self.stream.container.mux(packet)
        except av.error.FFmpegError as error:
            self.refused += 1
            self.reason = self.reason or _reason(error)

    def flush(self) -> None:
        if self.refused:
            self._post(BusWarning("sink", f"{self.name}: dropped {self.refused} packets "
                                  f"{self.stream.container.format.name} refused "
                                  f"({self.reason})"))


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
        Property("odd_size", str, "pad", "a size the encoder's chroma subsampling cannot hold "
                 "(641x359 in yuv420p): pad repeats the last column and row (642x360, every "
                 "input pixel kept), crop drops them (640x358)", choices=("pad", "crop")),
        Property("threads", int, 0, "encoder threads (0: as many as FFmpeg chooses)",
                 minimum=0),
    )
    example = ("stages:\n  sink: {name: av, codec: libx264, crf: 18, preset: medium,\n"
               "         options: {tune: film}}")

    @classmethod
    def check(cls, props: dict, given: frozenset) -> None:
        """Everything about the encoder and container that can be known before any media is
        opened: the encoder opens (on a small picture) with the settings, and the container,
        when set, holds the codec (else it is checked when the output is opened)."""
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
        if props["container"] and not _can_hold(props["container"], codec):
            raise ConfigError("stages.sink.codec", f"{props['container']} cannot hold '{name}' "
                              "video (choose another codec or container)")
        if props["bitrate"]:
            if props["crf"] is not None:
                raise ConfigError("stages.sink.bitrate", "cannot be combined with crf; set one")
            _parse_bitrate(props["bitrate"])
        _check_settings(codec, props, props["pix_fmt"] or (formats[0] if formats else "yuv420p"))

    def open(self, path: Path, streams: InputStreams) -> AvWriter:
        return AvWriter(Path(path), streams, self.props, self.post)


_ACCEPTED_SETTINGS: set[str] = set()  # of _check_settings, so each is probed once a process


def _check_settings(codec: av.Codec, props: dict, pix_fmt: str) -> None:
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

    def refusal(settings: dict, levels: str | None) -> str | None:
        encoding = _Encoding(64, 64, pix_fmt, Colour(levels), {}, info.time_base)
        return _refusal(codec.name, encoding, info, settings)

    reason = refusal(props, None)
    if reason is None:
        return
    plain = {**props, "crf": None, "preset": None, "bitrate": None, "options": {}}
    levels = None if refusal(plain, None) is None else "pc"
    if levels is not None:
        if refusal(plain, levels) is not None:
            raise ConfigError("stages.sink.codec", f"encoder '{codec.name}' does not open on a "
                              f"64x64 {pix_fmt} picture ({reason})")
        reason = refusal(props, levels)
        if reason is None:
            return
    alone = [(f"stages.sink.{key}", {**plain, key: props[key]}, props[key])
             for key in ("crf", "preset", "bitrate") if props[key] is not None]
    alone += [(f"stages.sink.options.{key}", {**plain, "options": {key: value}}, value)
              for key, value in props["options"].items()]
    for path, settings, value in alone:
        if refusal(settings, levels) is not None:
            raise ConfigError(path, f"encoder '{codec.name}' refused '{value}' ({reason})")
    raise ConfigError("stages.sink", f"encoder '{codec.name}' refused these settings together "
                      f"({reason})")


def _first_encoding(info: VideoStream, codec: av.Codec, props: dict) -> _Encoding:
    """The encoding tried first: the pictures' size, the pixel format asked for or the nearest
    the encoder takes, and the input's colour and time base as far as the encoder can carry
    them."""
    pix_fmt = props["pix_fmt"] or _best_pix_fmt(info.pix_fmt, codec)
    colour, conversion = _encoding(info.colour, info.pix_fmt, pix_fmt)
    return _Encoding(info.width, info.height, pix_fmt, colour, conversion,
                     _encoder_time_base(codec, info.time_base))


def _negotiate(codec: av.Codec, info: VideoStream, refused: _Encoding, props: dict,
               reason: str) -> _Encoding:
    """An encoding the encoder takes, adapted from one it refused as FFmpeg's format negotiation
    would: the size padded or cropped (``odd_size``) to the multiples its chroma subsampling
    needs, and full-range YUV for an encoder that takes no other (mjpeg); else a MediaError
    naming the limit."""
    fmt = av.VideoFormat(refused.pix_fmt)
    size = (refused.width, refused.height)
    steps = _subsampling(fmt)
    pad = props["odd_size"] == "pad"
    fitted = tuple(-(-n // step) * step if pad else n // step * step
                   for n, step in zip(size, steps))
    sizes = [size] + ([fitted] if fitted != size else [])
    ranges = [False] + ([True] if _kind(fmt) == "YUV" and refused.colour.range != "pc" else [])
    for (width, height), full_range in list(itertools.product(sizes, ranges))[1:]:
        colour, conversion = _encoding(info.colour, info.pix_fmt, refused.pix_fmt, full_range)
        candidate = replace(refused, width=width, height=height, colour=colour,
                            conversion=conversion)
        if _refusal(codec.name, candidate, info, props) is None:
            return candidate
    limit = f"; {refused.pix_fmt} needs {_size_rule(fmt)}" if fitted != size else ""
    raise MediaError(f"stages.sink: encoder '{codec.name}' refused {size[0]}x{size[1]} "
                     f"{refused.pix_fmt}{limit} ({reason}; see stages.sink.options and pix_fmt)")


def _size_rule(fmt: av.VideoFormat) -> str:
    """What a pixel format's chroma subsampling asks of the size: "even width and height"."""
    steps = _subsampling(fmt)
    if steps == (2, 2):
        return "even width and height"
    return " and ".join(f"an even {name}" if step == 2 else f"a {name} divisible by {step}"
                        for name, step in zip(("width", "height"), steps) if step > 1)


def _fit(plane: np.ndarray, height: int, width: int) -> np.ndarray:
    """The plane cropped, or padded by repeating its last row and column, to height x width."""
    plane = plane[:height, :width]
    pad = ((0, height - plane.shape[0]), (0, width - plane.shape[1]))
    return np.pad(plane, pad, mode="edge") if pad != ((0, 0), (0, 0)) else plane


def _configure(ctx, encoding: _Encoding, info: VideoStream, props: dict) -> None:
    """Tell an encoder (the output stream's, or a probe's) all it is given before it opens: size,
    format, timing, how the pictures are to be shown (colour, sample aspect ratio, field order,
    chroma location, which PyAV sets only as an option) and the user's settings."""
    ctx.width, ctx.height, ctx.pix_fmt = encoding.width, encoding.height, encoding.pix_fmt
    ctx.time_base = encoding.time_base
    ctx.framerate = info.fps or Fraction(25)
    for attribute, value in _colour_values(encoding.colour).items():
        setattr(ctx, attribute, value)
    if info.pixel_aspect != 1:
        ctx.sample_aspect_ratio = info.pixel_aspect
    if info.field_order is not None:
        ctx.field_order = _value_of(_FIELD_ORDERS, info.field_order, "field order")
    if props["bitrate"]:
        ctx.bit_rate = _parse_bitrate(props["bitrate"])
    options = _encoder_options(ctx, props)
    location = encoding.colour.chroma_location
    if location is not None:
        _value_of(_CHROMA_LOCATIONS, location, "chroma location")
        options["chroma_sample_location"] = location
    ctx.options = options


def _refusal(codec_name: str, encoding: _Encoding, info: VideoStream, props: dict) -> str | None:
    """Why the encoder refuses to open with these settings, or None when it opens (a probe: a
    context of its own, on one thread)."""
    ctx = av.codec.CodecContext.create(codec_name, "w")
    _configure(ctx, encoding, info, props)
    ctx.thread_count = 1
    if codec_name in _QUIET_PROBES:
        key, quiet = _QUIET_PROBES[codec_name]
        ctx.options = {**ctx.options, key: ":".join(filter(None, (ctx.options.get(key), quiet)))}
    with _ffmpeg_errors() as reason:
        try:
            ctx.open()
        except av.error.FFmpegError as error:
            return reason(error)
    return None


@contextlib.contextmanager
def _ffmpeg_errors():
    """Run the block with FFmpeg's log passed to PyAV (it drops it unless its logging is on) and
    held back from Python's logging; yields a function giving the text of the last error FFmpeg
    logged in the block, or of the exception raised, to say why an encoder refused."""
    quiet = av.logging.get_level() is None
    if quiet:
        av.logging.set_level(av.logging.ERROR)
    errors_before = av.logging.get_last_error()[0]

    def reason(error: Exception) -> str:
        count, last = av.logging.get_last_error()
        return last[2].strip() if count > errors_before and last[2].strip() else _reason(error)

    try:
        with av.logging.Capture():
            yield reason
    finally:
        if quiet:
            av.logging.set_level(None)


def _encoder_time_base(codec: av.Codec, time_base: Fraction) -> Fraction:
    """The input's time base, so pts stay exact; for an encoder that cannot code it, the finest
    one it can that keeps most of them exact, 1/d for the largest d within its limit dividing
    the input's denominator (1/90000 -> 1/45000), or a millisecond if finer. PyAV rescales each
    frame's pts to it."""
    limit = _TIME_BASE_DENOMINATORS.get(codec.canonical_name)
    if limit is None or time_base.denominator <= limit:
        return time_base
    divisor = next(d for d in range(limit, 0, -1) if time_base.denominator % d == 0)
    return min(Fraction(time_base.numerator, divisor), Fraction(1, 1000))


def _encoding(colour: Colour, picture_fmt: str, encoded_fmt: str,
              full_range: bool = False) -> tuple[Colour, dict]:
    """How the encoded video is to be shown, and the reformat arguments that make the pictures
    so: the input's colour, except that RGB pictures an encoder takes only as YUV become BT.709
    limited-range YUV, YUV encoded as RGB is full-range RGB, yuvj formats (and ``full_range``)
    are full range, and resampled chroma has no known siting."""
    source, encoded = av.VideoFormat(picture_fmt), av.VideoFormat(encoded_fmt)
    if _subsampling(source) != _subsampling(encoded):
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


def _can_hold(format_name: str, codec: av.Codec) -> bool:
    """Whether the muxer can store ``codec``'s streams (decoder and encoder names differ, e.g.
    srt and subrip, so codecs are compared by id)."""
    return codec.id in _held_codec_ids(format_name)


@functools.lru_cache(maxsize=None)
def _held_codec_ids(format_name: str) -> frozenset:
    with av.open(io.BytesIO(), "w", format=format_name) as container:
        names = container.supported_codecs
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


def _audio_encoder(format_name: str, wanted: str) -> str:
    """``wanted`` if the muxer holds it, else the first usual encoder it does (webm: opus)."""
    for name in (wanted, *_AUDIO_FALLBACKS):
        try:
            codec = av.Codec(name, "w")
        except (av.error.FFmpegError, ValueError):
            continue
        if _can_hold(format_name, codec):
            return name
    raise MediaError(f"stages.sink.audio_codec: {format_name} holds none of "
                     f"{', '.join((wanted, *_AUDIO_FALLBACKS))}")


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
