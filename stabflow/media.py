"""The data that passes between stages: a decoded frame's samples (:class:`Picture`), the frame
(:class:`Frame`), its grey analysis copy (:class:`Proxy`), and what the source says of the input
before any frame (:class:`VideoStream`, :class:`Colour`, :class:`PassthroughStream`,
:class:`InputStreams`). The stage contracts that take them are :mod:`stabflow.stage`'s.
Geometry follows :mod:`stabflow.geometry`: ``(x, y)`` points, full-resolution pixels, origin at
the frame centre."""

from __future__ import annotations

from dataclasses import dataclass, field
from fractions import Fraction
from typing import Any

import cv2
import numpy as np

from .geometry import Transform


@dataclass
class Picture:
    """A decoded frame's samples as planes, ready for warping without colour conversion.

    ``planes[i]`` is ``(h, w)`` or ``(h, w, channels)``, uint8 or uint16; ``scales[i]`` is the
    plane's ``(sx, sy)`` size relative to the frame (``(0.5, 0.5)`` for 4:2:0 chroma);
    ``black[i]`` is the sample value of black in that plane (16/128 for limited-range YUV).
    ``planes[0]`` is always luma (or grey); ``depth`` is the bits per sample. ``pix_fmt`` is
    FFmpeg's name of the planes' format (one of :data:`stabflow.pixels.PLANAR`), None where it
    is unknown (a picture built by hand); a compensator keeps it by returning
    ``dataclasses.replace(picture, planes=...)``.

    A compensated picture may say where it shows no input: ``uncovered``, ``(height, width)``
    bool at the frame's size, and ``shown``, the map from its output to its input frame it was
    resampled by (the warp with the compensator's zoom); the pipeline's fill then gives those
    pixels their values (:class:`Fill`). None: every pixel shows the input.
    """

    planes: list[np.ndarray]
    scales: list[tuple[float, float]]
    width: int
    height: int
    black: list[float]
    depth: int = 8
    pix_fmt: str | None = None
    uncovered: np.ndarray | None = field(default=None, repr=False)
    shown: Transform | None = field(default=None, repr=False)

    @classmethod
    def from_av(cls, frame) -> "Picture":
        """The samples of a PyAV ``av.VideoFrame``, as the av source reads them: in the frame's
        own format where it is planar, else converted to the nearest planar one that loses
        nothing (nv12 -> yuv420p, rgb24 -> gbrp; :func:`stabflow.pixels.working_format`), with
        black as the frame's colour range says. The planes view the frame's buffers (no copy)."""
        from . import pixels

        fmt = pixels.working_format(frame.format)
        if frame.format.name != fmt:
            frame = frame.reformat(format=fmt)
        bits = pixels.depth(fmt)
        dtype = np.dtype(np.uint8 if bits <= 8 else "<u2")
        planes, scales = [], []
        for plane in frame.planes:
            row = plane.line_size // dtype.itemsize
            array = np.frombuffer(plane, dtype=dtype).reshape(plane.height, row)[:, : plane.width]
            planes.append(array)
            scales.append((plane.width / frame.width, plane.height / frame.height))
        full_range = frame.color_range == 2  # AVCOL_RANGE_JPEG
        return cls(planes, scales, frame.width, frame.height, pixels.black(fmt, full_range),
                   bits, fmt)

    def to_av(self):
        """A new PyAV ``av.VideoFrame`` in ``pix_fmt`` holding a copy of the planes (no timing
        and no colour tags: FFmpeg converts it as untagged video)."""
        import av

        if self.pix_fmt is None:
            raise ValueError("the picture's pixel format is unknown (pix_fmt is None): build it "
                             "with Picture.from_av or give pix_fmt")
        frame = av.VideoFrame(self.width, self.height, self.pix_fmt)
        for plane, array in zip(frame.planes, self.planes, strict=True):
            row = plane.line_size // array.dtype.itemsize
            target = np.frombuffer(plane, dtype=array.dtype).reshape(plane.height, row)
            target[:, : plane.width] = array
        return frame

    def to_ndarray(self, format: str | None = None, **options) -> np.ndarray:
        """The picture as one array, as PyAV's ``VideoFrame.to_ndarray`` gives it:
        ``to_ndarray(format="rgb24")`` is ``(h, w, 3)`` uint8, ``format="gray"`` ``(h, w)``;
        None keeps ``pix_fmt`` (laid out as PyAV lays it out). ``options`` are PyAV's
        (``width``, ``height``, ``interpolation``, ``channel_last``, ...)."""
        return self.to_av().to_ndarray(format=format, **options)


@dataclass
class Frame:
    """One decoded video frame travelling through the pipeline."""

    index: int
    pts: int | None
    time_base: Fraction | None
    picture: Picture

    @classmethod
    def from_av(cls, frame, index: int) -> "Frame":
        """A PyAV ``av.VideoFrame`` as the ``index``-th frame: its pts and time base, and its
        samples as :meth:`Picture.from_av` reads them."""
        return cls(index, frame.pts, frame.time_base, Picture.from_av(frame))

    def to_ndarray(self, format: str | None = None, **options) -> np.ndarray:
        """The frame's picture as one array, as PyAV's ``VideoFrame.to_ndarray``
        (:meth:`Picture.to_ndarray`): ``frame.to_ndarray(format="rgb24")`` is ``(h, w, 3)``."""
        return self.picture.to_ndarray(format, **options)


@dataclass(frozen=True)
class Colour:
    """How the samples are to be shown: FFmpeg's names (``"tv"``, ``"bt709"``, ...); None where
    the input does not say. Carried to the encoder so players show the colours of the input."""

    range: str | None = None  # "tv" (limited) or "pc" (full)
    matrix: str | None = None  # colorspace: "bt709", "bt470bg", "smpte170m", "bt2020nc", ...
    primaries: str | None = None
    transfer: str | None = None  # color_trc
    chroma_location: str | None = None  # "left", "center", "topleft", ...


@dataclass(frozen=True)
class VideoStream:
    """What a stream's stages learn before its first frame (GStreamer's caps): the video's size,
    timing and sample format. ``frames`` and ``duration`` are None where the container does not
    say; ``fps`` is None for a stream with no nominal rate. ``pixel_aspect`` is the sample
    aspect ratio (1 for square pixels); ``rotation`` the display rotation in degrees
    counter-clockwise; ``field_order`` FFmpeg's name ("progressive", "tt", "bb", ...) or None."""

    width: int
    height: int
    fps: Fraction | None
    time_base: Fraction
    pix_fmt: str
    frames: int | None = None
    duration: float | None = None
    pixel_aspect: Fraction = Fraction(1)
    rotation: int = 0
    field_order: str | None = None
    colour: Colour = Colour()

    @property
    def seconds_per_frame(self) -> float:
        """1 / fps, or 1/25 for a stream without a nominal rate (to turn seconds into frames)."""
        return 1.0 / float(self.fps) if self.fps else 1.0 / 25


@dataclass(frozen=True)
class PassthroughStream:
    """A stream that is not stabilized (audio, subtitles): the sink copies or transcodes its
    items. ``template`` is the source's own handle for it, meaningful to a sink of the same
    plugin (the ``av`` sink copies PyAV streams); other sinks may drop what they cannot hold."""

    index: int
    type: str  # "audio", "subtitle", ...
    codec: str
    template: Any = None


@dataclass(frozen=True)
class InputStreams:
    """Everything a sink needs to know about the input, given explicitly (never the source's
    reader): the video stream, the passthrough streams and the container's metadata."""

    video: VideoStream
    others: tuple[PassthroughStream, ...] = ()
    metadata: dict = field(default_factory=dict)


@dataclass
class Proxy:
    """The grey, downscaled frame motion is measured on.

    ``image`` is ``(h, w)`` uint8; ``scale`` is full-resolution pixels per proxy pixel.
    """

    image: np.ndarray
    scale: float
    frame_width: int
    frame_height: int
    index: int

    @classmethod
    def from_picture(cls, picture: Picture, width: int, index: int) -> "Proxy":
        """The luma plane as 8-bit grey, downscaled (never up) to ``width`` pixels."""
        luma = picture.planes[0]
        if luma.ndim == 3:
            luma = luma[:, :, 0]
        if picture.depth > 8:
            luma = (luma >> (picture.depth - 8)).astype(np.uint8)
        proxy_width = min(width, picture.width)
        if proxy_width != picture.width:
            height = max(1, round(picture.height * proxy_width / picture.width))
            luma = cv2.resize(luma, (proxy_width, height), interpolation=cv2.INTER_AREA)
        else:
            luma = np.ascontiguousarray(luma)
        return cls(luma, picture.width / proxy_width, picture.width, picture.height, index)

    def to_frame(self, points: np.ndarray) -> np.ndarray:
        """Proxy pixel coordinates -> full-resolution, centre-origin coordinates."""
        points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        centre = np.array([(self.frame_width - 1) / 2.0, (self.frame_height - 1) / 2.0])
        return (points + 0.5) * self.scale - 0.5 - centre
