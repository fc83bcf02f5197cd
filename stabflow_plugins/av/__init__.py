"""PyAV source and sink: decode anything FFmpeg reads, encode with the user's settings, and
carry every other stream and all timing through untouched.

The rooms: :mod:`.source` (demux and decode), :mod:`.joins` (MPEG-TS timestamps read across
joins), :mod:`.colour` (colour and field-order names and conversions), :mod:`.containers` (what
a muxer holds), :mod:`.encoder` (probing, settings checks, negotiation), :mod:`.writer` (mux,
stream copy, audio transcode), :mod:`.sink` (the sink stage), :mod:`.ffmpeg_log` (FFmpeg's
error text); the pixel-format choice is :mod:`stabflow.pixels`.
"""

from stabflow import hookimpl

from .sink import AvSink
from .source import AvSource


@hookimpl
def stabflow_register_stages(registry):
    registry.register(AvSource)
    registry.register(AvSink)
