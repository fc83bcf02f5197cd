"""The av source: demuxes and decodes any input FFmpeg reads (a file, standard input, a pipe, a
URL of its protocols, a capture device: a :class:`~stabflow.Location`), yielding the video's
frames and the other streams' packets in demux order, and warning where the input is damaged,
cut or ends early.

Following PyAV's own examples: ``av.open`` as a context, ``thread_type = "AUTO"``.
"""

from __future__ import annotations

import itertools
import re
from fractions import Fraction

import av

from stabflow import Frame, InputStreams, PassthroughStream, Property, Source, VideoStream
from stabflow.bus import Warning as BusWarning
from stabflow.errors import MediaError
from stabflow.locations import FILE, Location
from stabflow.pixels import working_format

from .colour import FIELD_ORDERS, colour_of
from .ffmpeg_log import reason
from .joins import Joined

# Seconds a container's duration may exceed its streams' last packets by: audio encoders'
# priming and padding (AAC: up to 2048 samples, a quarter second at 8 kHz).
PRIMING = 0.3


class AvSource(Source):
    name = "av"
    description = ("Decodes any file FFmpeg reads (mp4, mkv, avi, mov; h264, hevc, vp9, ...) "
                   "with PyAV.")
    properties = (
        Property("threads", int, 0, "decoder threads (0: as many as FFmpeg chooses)", minimum=0),
    )
    example = "stages:\n  source: {name: av, threads: 0}"

    def open(self, location, video_only: bool = False) -> AvReader:
        return AvReader(Location.of(location), video_only, self.props["threads"], self.post)


class AvReader:
    """An open input. Iterating yields :class:`Frame` s and, unless ``video_only``, the packets of
    the other streams (PyAV packets: ``packet.stream_index`` is the ``index`` of their
    :class:`PassthroughStream`), in demux order. Stops with a bus warning at undecodable data.

    ``streams.video.pix_fmt`` is the planar format of the pictures (the decoder's own where it
    is planar, see :func:`stabflow.pixels.working_format`), which are read as
    :meth:`stabflow.Frame.from_av` reads them; ``streams.video.colour`` holds the first decoded
    frame's tags. PyAV exposes no chroma location, so it stays None.
    """

    def __init__(self, location: Location, video_only: bool, threads: int, post):
        self._post = post
        self.path = location  # how messages name the input
        try:
            self.container = av.open(location.opened("r"), format=location.format,
                                     options={k: str(v) for k, v in location.options.items()})
        except av.error.FFmpegError as error:
            what = "not a media file FFmpeg can read" if location.kind == FILE else \
                "cannot be opened"
            raise MediaError(f"{location}: {what} ({reason(error)})") from None
        except ValueError as error:  # an unknown demuxer (format) name
            raise MediaError(f"{location}: {error}") from None
        if not self.container.streams.video:
            kinds = sorted({s.type for s in self.container.streams}) or ["no streams"]
            self.container.close()
            raise MediaError(f"{location}: has no video stream (found: {', '.join(kinds)})")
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
        # Frame threads hold a frame each before the first comes out: a live input, whose
        # latency counts, decodes with slice threads only.
        self.video.thread_type = "AUTO" if self.path.rereadable else "SLICE"
        ctx.thread_count = threads
        others = [s for s in self.container.streams if s.index != self.video.index
                  and s.type in ("audio", "subtitle") and self._known(s)]
        self.frames_read = 0
        self._first_time = self._last_time = None
        self._last_pts = None  # the last picture's pts, after _advance
        self._retimed = None  # (pictures _advance moved, the first one's frame index)
        self._others_end = 0.0  # where the other streams' packets end, seconds
        self._shifted = 0.0  # seconds a joined file's timestamps were moved by (Joined)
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
        self._working = working_format(item.format)
        passed = () if video_only else tuple(map(_passthrough, others))
        self.streams = InputStreams(self._describe(item), passed, dict(self.container.metadata))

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
                           FIELD_ORDERS.get(stream.codec_context.field_order),
                           colour_of(first))

    def __iter__(self):
        items, self._primed = self._primed, []
        for item in itertools.chain(items, self._items):
            if isinstance(item, av.VideoFrame):
                self._advance(item)
                yield self._frame(item)
            else:
                yield item
        if self._retimed:
            count, first = self._retimed
            self._post(BusWarning("source", f"{self.path}: {count} pictures had a timestamp "
                                  f"that did not advance (the first at frame {first}); each "
                                  "was placed one time-base tick after the one before, so "
                                  "every picture is kept"))

    def _advance(self, native: av.VideoFrame) -> None:
        """Give a picture whose pts does not come after the previous one's the smallest step
        after it, one tick of the time base: a variable-rate clip may repeat timestamps (and a
        decoder may return a picture late after damaged data), which no encoder takes, and
        every decoded picture is kept. The count is said once, at the end."""
        if native.pts is None:
            return
        if self._last_pts is not None and native.pts <= self._last_pts:
            count, first = self._retimed or (0, self.frames_read)
            self._retimed = (count + 1, first)
            native.pts = self._last_pts + 1
        self._last_pts = native.pts

    def _demux(self, others, passing: bool):
        """Decoded video frames (PyAV's) and, if ``passing``, the packets of the other streams,
        in demux order. The other streams are read either way: where they end tells a cut file
        from one whose audio outlasts its video."""
        joined = Joined.of(self.container, self.path, self._post)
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
                                          f"{reason(error)}", self.frames_read))
                    continue
                yield from decoded
        except av.error.FFmpegError as error:
            # A stream that stalls past its read timeout, or breaks off, ends the input there.
            what = "stopped reading" if self.path.kind == FILE else "the stream ended"
            self._post(BusWarning("source", f"{self.path}: {what} at frame {self.frames_read}: "
                                  f"{reason(error)}; kept the frames received before",
                                  self.frames_read))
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
        duration :data:`PRIMING` more (it may count audio priming and padding)."""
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
        file_end = max(last + 2 * step, others_end) + PRIMING - _seconds(
            self.container.start_time, Fraction(1, av.time_base))
        file_declared = (self.container.duration or 0) / av.time_base
        if video_end < declared or file_end < file_declared:
            self._post(BusWarning("source", f"{self.path}: video ends at "
                                  f"{last + step - start:.3f} s but the file declares "
                                  f"{max(declared, file_declared):.3f} s (truncated?); kept the "
                                  f"{self.frames_read} frames that decoded", self.frames_read))

    def _frame(self, native: av.VideoFrame) -> Frame:
        if native.format.name != self._working:  # a stream whose format changes midway
            native = native.reformat(format=self._working)
        if native.pts is not None and native.time_base:
            self._last_time = float(native.pts * native.time_base)
            if self._first_time is None:
                self._first_time = self._last_time
        frame = Frame.from_av(native, self.frames_read)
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


def _seconds(time, time_base) -> float:
    return float(time * time_base) if time is not None else 0.0


def _passthrough(stream) -> PassthroughStream:
    return PassthroughStream(stream.index, stream.type, stream.codec_context.name, stream)
