"""Small synthetic media files for the tests: textured moving video, a sine tone, odd timestamps."""

from __future__ import annotations

from fractions import Fraction
from pathlib import Path

import av
import numpy as np


def textured_frames(n: int, width: int = 160, height: int = 120, shift=(1.0, 0.5), seed: int = 0):
    """BGR frames of a random texture translating by ``shift`` pixels per frame."""
    import cv2

    rng = np.random.default_rng(seed)
    big = cv2.resize(rng.integers(0, 256, (height // 4 + 20, width // 4 + 20, 3), dtype=np.uint8),
                     (width + 80, height + 80), interpolation=cv2.INTER_CUBIC)
    for i in range(n):
        m = np.float32([[1, 0, -40 - shift[0] * i], [0, 1, -40 - shift[1] * i]])
        yield cv2.warpAffine(big, m, (width, height), borderMode=cv2.BORDER_REFLECT)


def write_clip(path: Path, n_frames: int = 24, width: int = 160, height: int = 120,
               codec: str = "libx264", pix_fmt: str = "yuv420p", rate: int = 24,
               vfr: bool = True, audio: str | None = "aac", subtitles: bool = False,
               rotation: int = 0, metadata: dict | None = None, frames=None) -> dict:
    """Write a clip; return what was written (pts in seconds, audio sample count)."""
    time_base = Fraction(1, 1000)
    pts_ms = []
    t = 0
    for i in range(n_frames):
        pts_ms.append(t)
        # odd timestamps: alternate 33 ms and 50 ms steps (variable frame rate) when vfr
        t += (33 if i % 2 else 50) if vfr else round(1000 / rate)
    frames = frames if frames is not None else textured_frames(n_frames, width, height)
    samples = 0
    with av.open(str(path), "w", options={"movflags": "faststart"} if str(path).endswith("mp4") else {}) as out:
        if metadata:
            out.metadata.update(metadata)
        video = out.add_stream(codec, rate=rate)
        video.width, video.height, video.pix_fmt = width, height, pix_fmt
        video.time_base = time_base
        video.codec_context.time_base = time_base
        if rotation:
            video.set_display_rotation(rotation)
        tone = None
        if audio:
            tone = out.add_stream(audio, rate=8000)
            tone.layout = "mono"
        if subtitles:
            sub = out.add_stream("mov_text" if str(path).endswith("mp4") else "subrip")
        for pts, image in zip(pts_ms, frames):
            frame = av.VideoFrame.from_ndarray(image, format="bgr24").reformat(format=pix_fmt)
            frame.pts, frame.time_base = pts, time_base
            for packet in video.encode(frame):
                out.mux(packet)
        for packet in video.encode(None):
            out.mux(packet)
        if tone is not None:
            duration = (pts_ms[-1] + 50) / 1000
            total = int(8000 * duration)
            fmt = tone.codec_context.codec.audio_formats[0].name
            block = 1024
            for start in range(0, total, block):
                count = min(block, total - start)
                wave = 0.3 * np.sin(2 * np.pi * 440 * (np.arange(start, start + count) / 8000))
                dtype = np.int16 if fmt.startswith("s16") else np.float32
                data = (wave * 32767).astype(np.int16) if dtype is np.int16 else wave.astype(np.float32)
                frame = av.AudioFrame.from_ndarray(data.reshape(1, -1), format=fmt, layout="mono")
                frame.sample_rate, frame.pts = 8000, start
                frame.time_base = Fraction(1, 8000)
                for packet in tone.encode(frame):
                    out.mux(packet)
                samples += count
            for packet in tone.encode(None):
                out.mux(packet)
    return {"pts": [p / 1000 for p in pts_ms], "audio_samples": samples}


def probe(path: Path) -> dict:
    """What a user would check with ffprobe: frames, pts, audio, streams, metadata."""
    with av.open(str(path)) as container:
        info = {"metadata": dict(container.metadata),
                "streams": [(s.type, s.codec_context.name) for s in container.streams]}
        video = container.streams.video[0]
        info.update(width=video.codec_context.width, height=video.codec_context.height,
                    pix_fmt=video.codec_context.format.name)
        pts, rotation, frames = [], None, []
        for frame in container.decode(video=0):
            pts.append(float(frame.pts * frame.time_base))
            rotation = frame.rotation if rotation is None else rotation
            frames.append(frame.to_ndarray(format="gray"))
        info.update(pts=pts, rotation=rotation, frames=frames)
    with av.open(str(path)) as container:
        audio_samples = 0
        if container.streams.audio:
            for frame in container.decode(audio=0):
                audio_samples += frame.samples
        info["audio_samples"] = audio_samples
    return info
