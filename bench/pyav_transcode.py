"""The plain transcode through PyAV, for machines without an ``ffmpeg`` on the PATH: decode and
re-encode the video with the bench's shared settings (libx264, preset medium, crf 18, yuv420p),
nothing else (no audio: the generated clips have none).

Usage: ``python bench/pyav_transcode.py IN OUT``.
"""

from __future__ import annotations

import sys

import av


def main(source: str, target: str) -> None:
    with av.open(source) as inp, av.open(target, "w") as out:
        stream = inp.streams.video[0]
        stream.thread_type = "AUTO"
        video = out.add_stream("libx264", rate=stream.average_rate,
                               options={"crf": "18", "preset": "medium"})
        video.width, video.height, video.pix_fmt = stream.width, stream.height, "yuv420p"
        for frame in inp.decode(stream):
            frame = frame if frame.format.name == "yuv420p" else frame.reformat(format="yuv420p")
            frame.pts = None
            for packet in video.encode(frame):
                out.mux(packet)
        for packet in video.encode(None):
            out.mux(packet)


if __name__ == "__main__":
    main(*sys.argv[1:3])
