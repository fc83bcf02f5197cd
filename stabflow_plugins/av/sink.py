"""The av sink: its settings, what is checked of them before any media is opened, and the
writer it opens (:mod:`.writer`)."""

from __future__ import annotations

import av

from stabflow import InputStreams, Property, Sink
from stabflow.errors import ConfigError, NoEffect, UsageError
from stabflow.locations import Location
from stabflow.suggest import shown

from .containers import VIDEO_ENCODERS, can_hold, unwritable, video_encoder
from .encoder import check_settings, parse_bitrate
from .writer import AvWriter, written_for


class AvSink(Sink):
    name = "av"
    description = ("Encodes with PyAV (libx264 by default) and remuxes every other stream "
                   "untouched; output pts equal input pts.")
    properties = (
        Property("container", str, None, "container format (mp4, matroska, mov, ...); "
                 "null: from the output file's extension", nullable=True),
        Property("codec", str, None, "video encoder; null: the container's (libx264 where "
                 "it holds H.264: mp4, matroska, mov, mpegts; libvpx-vp9 in webm; gif in gif)",
                 nullable=True),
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
        when set, holds the codec. Without a codec or a container the encoder is the output
        name's container's: the settings must suit one of those it may be, and are checked
        against it when the output is named (:meth:`check_output`)."""
        if props["container"] and props["container"] not in av.formats_available:
            raise ConfigError("stages.sink.container", f"no muxer '{props['container']}' in "
                              "this FFmpeg")
        if props["bitrate"]:
            if props["crf"] is not None:
                raise NoEffect("stages.sink.bitrate", "cannot be combined with crf; set one",
                               ("crf",), mutual=True)
            parse_bitrate(props["bitrate"])
        if props["codec"] or props["container"]:
            cls._check_encoder(video_encoder(None, props["container"], props["codec"]), props)
            return
        # The output's name will choose among these: the settings must suit one of them (the
        # first's refusal is the one said), and suit the chosen one when the output is named.
        refusals = []
        for name in VIDEO_ENCODERS:
            try:
                cls._check_encoder(name, props)
                return
            except ConfigError as refusal:
                refusals.append(refusal)
        raise refusals[0]

    @staticmethod
    def _check_encoder(name: str, props: dict) -> None:
        """The encoder ``name`` exists, takes the pixel format asked for, fits the container
        when one is set, and opens with the settings."""
        try:
            codec = av.codec.Codec(name, "w")
        except (av.error.FFmpegError, ValueError):
            raise ConfigError("stages.sink.codec", f"no encoder {shown(name)} in this FFmpeg") \
                from None
        if codec.type != "video":
            raise ConfigError("stages.sink.codec", f"'{name}' is not a video encoder")
        formats = [f.name for f in codec.video_formats or ()]
        if props["pix_fmt"] and formats and props["pix_fmt"] not in formats:
            raise ConfigError("stages.sink.pix_fmt", f"'{name}' cannot encode "
                              f"'{props['pix_fmt']}' (it can: {', '.join(formats)})")
        if props["container"] and not can_hold(props["container"], codec):
            raise ConfigError("stages.sink.codec", f"{props['container']} cannot hold '{name}' "
                              "video (choose another codec or container)")
        check_settings(codec, props, props["pix_fmt"] or (formats[0] if formats else "yuv420p"))

    def check_output(self, location) -> None:
        """Refuse an output FFmpeg would find no container for by its name (``-o noext``, ``-o
        -`` without ``--format``) or whose container cannot hold the codec, before any media
        is opened (the writer would find out only after an analysis pass)."""
        location = Location.of(location)
        codec = self._codec(location)
        why = unwritable(location, self.props["container"], codec)
        if why is not None:
            raise UsageError(why)
        if not (self.props["codec"] or self.props["container"]):  # the name chose the encoder
            self._check_encoder(codec, self.props)

    def open(self, location, streams: InputStreams) -> AvWriter:
        location = Location.of(location)
        props = {**self.props, "codec": self._codec(written_for(location))}
        return AvWriter(location, streams, props, self.post)

    def _codec(self, target: Location) -> str:
        return video_encoder(target, self.props["container"], self.props["codec"])
