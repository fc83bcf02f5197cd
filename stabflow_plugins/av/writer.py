"""The av sink's writer: muxes the encoded video with the input's other streams, copied packet
for packet, or audio transcoded where the container cannot hold it as it is.

Following PyAV's own examples: pts and time base handed to the encoder, packets of non-video
streams remuxed as they are, the encoder flushed.
"""

from __future__ import annotations

from dataclasses import replace
from fractions import Fraction

import av
import numpy as np

from stabflow import Frame, InputStreams, PassthroughStream, VideoStream
from stabflow.bus import Warning as BusWarning
from stabflow.errors import MediaError
from stabflow.files import target_of
from stabflow.locations import FILE, Location
from stabflow.pixels import PLANAR, kind, subsampling

from .colour import colour_values
from .containers import (HVC1, KEEP_NEGATIVE_TS, NO_PTS_FORMATS, audio_encoder, can_hold,
                         holds_audio, unwritable)
from .encoder import configure, first_encoding, negotiate, size_rule
from .ffmpeg_log import ffmpeg_errors, reason


def written_for(location: Location) -> Location:
    """The output ``location`` is written for, to name it in messages and to choose its muxer
    by: a file's target when the runner writes its temporary file (:func:`target_of`)."""
    if location.kind != FILE:
        return location
    return Location.of(target_of(location.path))


class AvWriter:
    """An open output: one encoded video stream plus the input's other streams, copied (or
    audio transcoded where the container cannot hold it). Everything about the input comes from
    ``streams``: metadata, the video's description (size, timing, colour, aspect, field order)
    and the passthrough streams, whose ``template`` must be a PyAV stream to be copied (the av
    source's); ``passthrough`` takes PyAV packets and routes each by ``packet.stream_index``.

    Settings the encoder refuses for these pictures are adapted once, as FFmpeg's format
    negotiation would (see :func:`negotiate`): a size its chroma subsampling cannot hold is
    padded or cropped (``odd_size``), with a warning; full range for an encoder taking no other.
    """

    def __init__(self, location: Location, streams: InputStreams, props: dict, post):
        self._post = post
        self.props = props
        self.streams = streams
        self.location = location
        self.target = written_for(location)  # the runner writes a file's temporary file
        info = streams.video
        if info.pix_fmt not in PLANAR:
            raise MediaError(f"stages.sink: cannot encode pictures in '{info.pix_fmt}' "
                             f"(planar formats only: {', '.join(sorted(PLANAR))})")
        codec = av.codec.Codec(props["codec"], "w")  # checked by AvSink.check
        self.encoding = first_encoding(info, codec, props)
        self._palette = None
        if codec.name == "gif" and not props["pix_fmt"]:  # a palette of each picture's own
            self.encoding = replace(self.encoding, pix_fmt="pal8", conversion={})
            self._palette = _Palette(info)
        self._tags = colour_values(info.colour)  # the pictures' own
        if kind(av.VideoFormat(info.pix_fmt)) == "RGB" != \
                kind(av.VideoFormat(self.encoding.pix_fmt)) and not props["pix_fmt"]:
            levels = "full" if self.encoding.colour.range == "pc" else "limited"
            post(BusWarning("sink", f"{info.pix_fmt} input: encoder '{codec.name}' takes no RGB; "
                            f"converted to {self.encoding.pix_fmt} (BT.709, {levels} range). To "
                            "keep RGB set stages.sink.codec to libx264rgb or libx265"))
        try:
            self._open()
        except _EncoderRefused as refused:
            self.encoding = negotiate(codec, info, self.encoding, props, refused.reason)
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
            needs = size_rule(av.VideoFormat(self.encoding.pix_fmt))
            self._post(BusWarning("sink", f"{info.width}x{info.height}: {self.encoding.pix_fmt} "
                                  f"needs {needs}; {done} to {size[0]}x{size[1]}"))

    def _start(self, copy: bool, why: str = "") -> None:
        """Open the output, add every stream and write the header, so a refusal surfaces here."""
        # What AvSink.check_output refuses before any media is opened, for a writer opened
        # without it (the temporary name keeps the target's extension).
        unfit = unwritable(self.target, self.props["container"], self.props["codec"])
        if unfit is not None:
            raise MediaError(unfit)
        location = self.location
        try:
            self.container = av.open(location.opened("w"), "w",
                                     format=self.props["container"] or location.format,
                                     options={k: str(v) for k, v in location.options.items()})
        except av.error.FFmpegError as error:
            raise MediaError(f"{self.target}: cannot create output ({reason(error)})") from None
        # The same input and settings make the same bytes: without it some muxers write a
        # random id or the time of writing (Matroska's SegmentUID, MXF's UMIDs).
        self.container.options["fflags"] = "+bitexact"
        if self.container.format.name in KEEP_NEGATIVE_TS:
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
        with ffmpeg_errors() as logged:
            try:
                self.video.codec_context.open()
            except av.error.FFmpegError as error:
                raise _EncoderRefused(logged(error)) from None
        try:
            self.container.start_encoding()
        except av.error.FFmpegError as error:
            if copying:
                raise _HeaderRejected(reason(error)) from None
            raise MediaError(f"{self.target}: {self.container.format.name} refused the streams "
                             f"({reason(error)})") from None

    def _add_video(self, info: VideoStream):
        props, fmt = self.props, self.container.format.name
        codec_name = props["codec"]
        stream = self.container.add_stream(codec_name, rate=info.fps or Fraction(25))
        configure(stream.codec_context, self.encoding, info, props)
        if fmt in HVC1 and stream.codec_context.codec.canonical_name == "hevc":
            stream.codec_context.codec_tag = "hvc1"
        stream.time_base = self.encoding.time_base
        # FFmpeg's own default (frame and slice threading). PyAV's default, slice threading
        # alone, makes libx264 cut every frame into slices on sliced threads: a different,
        # slower encode than ffmpeg's with the same settings.
        stream.thread_type = "AUTO"
        if props["threads"]:
            stream.codec_context.thread_count = props["threads"]
        if fmt in NO_PTS_FORMATS and "bf" not in props["options"]:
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
        if can_hold(fmt, template.codec_context.codec) and (copy or other.type != "audio"):
            stream = self.container.add_stream_from_template(template)
            stream.metadata.update(template.metadata)
            return _Copy(stream, f"{other.type} stream #{other.index} ({other.codec})",
                         self._post)
        if other.type == "audio" and not holds_audio(fmt):
            self._post(BusWarning("sink", f"audio stream #{other.index} ({other.codec}): {fmt} "
                                  "holds no audio: dropped"))
            return None
        if other.type == "audio":
            audio = audio_encoder(fmt, self.props["audio_codec"])
            reason = f"{fmt} refused a copy: {why}" if why else f"cannot be stored in {fmt}"
            self._post(BusWarning("sink", f"audio stream #{other.index} ({other.codec}) "
                                  f"{reason}: transcoding to {audio}"))
            return _AudioTranscode(self.container, template, audio)
        self._post(BusWarning("sink", f"{other.type} stream #{other.index} ({other.codec}) "
                              f"cannot be stored in {fmt}: dropped"))
        return None

    def write(self, frame: Frame) -> None:
        native = self._native(frame)
        if self._palette is not None:
            for paletted in self._palette(native):
                self._encode(paletted)
            return
        if native.format.name != self.encoding.pix_fmt or self.encoding.conversion:
            native = native.reformat(format=self.encoding.pix_fmt, **self.encoding.conversion)
        self._encode(native)

    def _encode(self, native: av.VideoFrame | None) -> None:
        for packet in self.video.encode(native):
            self.container.mux(packet)

    def _native(self, frame: Frame) -> av.VideoFrame:
        """The picture as a new av.VideoFrame of the encoder's size (padded or cropped to it),
        with its timing and the input's colour tags (which a conversion reads)."""
        encoding, picture = self.encoding, frame.picture
        # Planes after the first are chroma (or, in gbrp, full size: its subsampling is 1x1).
        steps = subsampling(av.VideoFormat(self.streams.video.pix_fmt))
        planes = []
        for index, array in enumerate(picture.planes):
            across, down = steps if index else (1, 1)
            planes.append(_fit(array, -(-encoding.height // down), -(-encoding.width // across)))
        native = replace(picture, planes=planes, width=encoding.width, height=encoding.height,
                         pix_fmt=self.streams.video.pix_fmt).to_av()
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
                for paletted in self._palette(None) if self._palette is not None else ():
                    self._encode(paletted)
                self._encode(None)
                for handler in self._streams.values():
                    if handler is not None:
                        handler.flush()
        finally:
            self.container.close()


class _Palette:
    """Pictures as a GIF holds them best: pal8, each with a palette of its own (FFmpeg's
    palettegen, ``stats_mode=single``, then paletteuse with ``new=1``: the colours of that
    picture, dithered), rather than one fixed table (rgb8's 3-3-2 bits). Called with each
    picture, then None at the end; returns the pictures ready, in order."""

    def __init__(self, info: VideoStream):
        import av.filter

        graph = av.filter.Graph()
        self._source = graph.add_buffer(width=info.width, height=info.height,
                                        format=info.pix_fmt, time_base=info.time_base)
        split = graph.add("split")
        generate = graph.add("palettegen", "stats_mode=single")
        use = graph.add("paletteuse", "new=1")
        self._sink = graph.add("buffersink")
        self._source.link_to(split)
        split.link_to(generate, 0, 0)
        split.link_to(use, 1, 0)
        generate.link_to(use, 0, 1)
        use.link_to(self._sink)
        graph.configure()

    def __call__(self, native: av.VideoFrame | None) -> list[av.VideoFrame]:
        self._source.push(native)
        ready = []
        while True:
            try:
                ready.append(self._sink.pull())
            except (av.error.BlockingIOError, av.error.EOFError):
                return ready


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
            self.reason = self.reason or reason(error)

    def flush(self) -> None:
        if self.refused:
            self._post(BusWarning("sink", f"{self.name}: dropped {self.refused} packets "
                                  f"{self.stream.container.format.name} refused "
                                  f"({self.reason})"))


class _AudioTranscode:
    """Decodes an audio stream's packets and encodes them with ``codec`` (resampled to its
    first sample format, at the input's rate and channel count)."""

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


def _fit(plane: np.ndarray, height: int, width: int) -> np.ndarray:
    """The plane cropped, or padded by repeating its last row and column, to height x width."""
    plane = plane[:height, :width]
    pad = ((0, height - plane.shape[0]), (0, width - plane.shape[1]))
    return np.pad(plane, pad, mode="edge") if pad != ((0, 0), (0, 0)) else plane

