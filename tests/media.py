"""Small synthetic media files for the tests: textured moving video, a sine tone, subtitles and
odd timestamps, written and read back with PyAV (what a user would check with ffprobe)."""

from __future__ import annotations

import struct
from fractions import Fraction
from pathlib import Path

import av
import numpy as np
import pytest

import stabflow

SUBTITLES = ("first line", "second line")


@pytest.fixture(autouse=True)
def only_named_plugins(monkeypatch):
    """Import into a test module whose runs need only the named plugins, not the default
    stages (sift, fuzzy, ...)."""
    monkeypatch.setenv("STABFLOW_DISABLE_PLUGIN_AUTOLOAD", "1")


def stabilizer(write_pipeline, **stages):
    """A function running the test chain (``stages`` replacing parts of it) with the PyAV source
    and sink on ``source`` into ``target`` with sink settings; it returns the run's summary."""
    from conftest import TEST_STAGES

    pipeline = write_pipeline(plugins=[str(TEST_STAGES), "stabflow_plugins.av"], stages=stages)

    def run(source: Path, target: Path, **sink):
        overrides = {f"sink.{key}": value for key, value in sink.items()}
        return stabflow.Pipeline.from_yaml(pipeline).run(source, target, **overrides)

    return run


def require_encoders(*names):
    missing = [name for name in names if name and not has_encoder(name)]
    if missing:
        pytest.skip(f"this PyAV build has no encoder {', '.join(missing)}")


def leftovers(directory: Path) -> list[str]:
    """Temporary output files left in ``directory``."""
    return [p.name for p in directory.iterdir() if ".partial" in p.name]


def has_encoder(name: str) -> bool:
    """Whether this PyAV build can encode with ``name``."""
    try:
        return av.Codec(name, "w").is_encoder
    except av.error.FFmpegError:
        return False
    except ValueError:
        return False


def textured_frames(n: int, width: int = 160, height: int = 120, shift=(1.0, 0.5), seed: int = 0):
    """BGR frames of a random texture translating by ``shift`` pixels per frame."""
    import cv2

    rng = np.random.default_rng(seed)
    big = cv2.resize(rng.integers(0, 256, (height // 4 + 20, width // 4 + 20, 3), dtype=np.uint8),
                     (width + 80, height + 80), interpolation=cv2.INTER_CUBIC)
    for i in range(n):
        m = np.float32([[1, 0, -40 + shift[0] * i], [0, 1, -40 + shift[1] * i]])
        yield cv2.warpAffine(big, m, (width, height), borderMode=cv2.BORDER_REFLECT)


def write_clip(path: Path, n_frames: int = 24, width: int = 160, height: int = 120,
               codec: str = "libx264", pix_fmt: str = "yuv420p", rate: int = 24,
               vfr: bool = True, audio: str | None = "aac", audio_rate: int = 8000,
               subtitles: bool = False, rotation: int = 0, metadata: dict | None = None,
               frames=None, tags: dict | None = None, pts_ms: list[int] | None = None) -> dict:
    """Write a clip; return what was written (pts in seconds, audio sample count).

    With ``vfr`` the frames step alternately 50 ms and 33 ms (variable frame rate); ``subtitles``
    adds a text subtitle stream (mov_text in mp4/mov, subrip elsewhere) holding ``SUBTITLES``.
    ``tags`` are PyAV codec-context attributes describing the video (``color_range``,
    ``colorspace``, ``color_primaries``, ``color_trc``, ``sample_aspect_ratio``,
    ``field_order``), set on the encoder and, the colour ones, on every frame. ``frames`` are
    BGR arrays, or av.VideoFrames in ``pix_fmt`` taken as they are. ``pts_ms`` gives the frames'
    timestamps in milliseconds instead (repeated ones too, as some variable-rate clips have).
    """
    path = Path(path)
    time_base = Fraction(1, 1000)
    if pts_ms is None:
        pts_ms = []
        t = 0
        for i in range(n_frames):
            pts_ms.append(t)
            t += (33 if i % 2 else 50) if vfr else round(1000 / rate)
    end_ms = pts_ms[-1] + 50
    frames = frames if frames is not None else textured_frames(n_frames, width, height)
    samples = 0
    options = {"movflags": "faststart"} if path.suffix in (".mp4", ".mov") else {}
    with av.open(str(path), "w", options=options) as out:
        if metadata:
            out.metadata.update(metadata)
        video = out.add_stream(codec, rate=rate)
        video.width, video.height, video.pix_fmt = width, height, pix_fmt
        video.time_base = time_base
        video.codec_context.time_base = time_base
        if codec == "libx265":
            video.options = {"x265-params": "log-level=error"}
        if rotation:
            video.set_display_rotation(rotation)
        for attribute, value in (tags or {}).items():
            setattr(video.codec_context, attribute, value)
        frame_tags = {k: v for k, v in (tags or {}).items() if k.startswith("colo")}
        tone = None
        if audio:
            tone = out.add_stream(audio, rate=audio_rate)
            tone.layout = "mono"
        text = None
        if subtitles:
            text_codec = "mov_text" if path.suffix in (".mp4", ".mov") else "subrip"
            text = out.add_mux_stream(text_codec, time_base=time_base)
        for pts, image in zip(pts_ms, frames):
            frame = image if isinstance(image, av.VideoFrame) else \
                av.VideoFrame.from_ndarray(image, format="bgr24").reformat(format=pix_fmt)
            frame.pts, frame.time_base = pts, time_base
            for attribute, value in frame_tags.items():
                setattr(frame, attribute, value)
            for packet in video.encode(frame):
                out.mux(packet)
        for packet in video.encode(None):
            out.mux(packet)
        if text is not None:
            step = end_ms // len(SUBTITLES)
            for i, line in enumerate(SUBTITLES):
                data = line.encode()
                if text_codec == "mov_text":
                    data = struct.pack(">H", len(data)) + data
                packet = av.Packet(data)
                packet.stream, packet.time_base = text, time_base
                packet.pts = packet.dts = i * step
                packet.duration = step - 10
                out.mux(packet)
        if tone is not None:
            total = audio_rate * end_ms // 1000
            block = 1024
            for start in range(0, total, block):
                count = min(block, total - start)
                wave = 0.3 * np.sin(2 * np.pi * 440 * np.arange(start, start + count) / audio_rate)
                frame = av.AudioFrame.from_ndarray(wave.astype(np.float32).reshape(1, -1),
                                                   format="fltp", layout="mono")
                frame.sample_rate, frame.pts = audio_rate, start
                frame.time_base = Fraction(1, audio_rate)
                for packet in tone.encode(frame):
                    out.mux(packet)
                samples += count
            for packet in tone.encode(None):
                out.mux(packet)
    return {"pts": [p / 1000 for p in pts_ms], "audio_samples": samples}


def probe(path: Path) -> dict:
    """What a user would check with ffprobe: frames, pts, audio, streams, metadata, packets."""
    with av.open(str(path)) as container:
        info = {"metadata": dict(container.metadata), "format": container.format.name,
                "streams": [(s.type, s.codec_context.name) for s in container.streams]}
        video = container.streams.video[0]
        info.update(width=video.codec_context.width, height=video.codec_context.height,
                    pix_fmt=video.codec_context.format.name, video_codec=video.codec_context.name)
        pts, rotation, frames, last = [], None, [], None
        for frame in container.decode(video=0):
            pts.append(float(frame.pts * frame.time_base))
            rotation = frame.rotation if rotation is None else rotation
            frames.append(frame.to_ndarray(format="gray"))
            last = frame
        # The video's own duration: first pts to the end of the last frame (0 s long in avi).
        duration = pts[-1] - pts[0] + float((last.duration or 0) * last.time_base)
        info.update(pts=pts, rotation=rotation, frames=frames, duration=duration)
    with av.open(str(path)) as container:
        others = [s for s in container.streams if s.type in ("audio", "subtitle")]
        packets = {s.type: [] for s in others}
        for packet in container.demux(*others) if others else ():
            if packet.size:
                packets[packet.stream.type].append(bytes(packet))
        info["audio_packets"] = packets.get("audio", [])
        info["subtitle_packets"] = packets.get("subtitle", [])
    with av.open(str(path)) as container:
        audio_samples, audio_start = 0, None
        if container.streams.audio:
            for frame in container.decode(audio=0):
                if audio_start is None:
                    audio_start = float(frame.pts * frame.time_base)
                audio_samples += frame.samples
            info["audio_rate"] = container.streams.audio[0].codec_context.sample_rate
        info.update(audio_samples=audio_samples, audio_start=audio_start)
    return info


def h264_vui(path: Path) -> dict:
    """The VUI of an mp4's H.264 sequence parameter set, for what PyAV does not expose and
    ffprobe reports from it: ``chroma_loc`` (chroma_sample_loc_type, FFmpeg's location minus 1),
    ``full_range``, ``primaries``, ``transfer`` and ``matrix`` where present."""
    with av.open(str(path)) as container:
        avcc = container.streams.video[0].codec_context.extradata
    length = int.from_bytes(avcc[6:8], "big")
    bits = _Bits(avcc[9:8 + length].replace(b"\0\0\3", b"\0\0"))  # NAL header skipped
    profile = bits.u(8)
    bits.u(16), bits.ue()  # constraints and level, sps id
    if profile in (100, 110, 122, 244, 44, 83, 86, 118, 128, 138, 139, 134, 135):
        if bits.ue() == 3:  # chroma_format_idc
            bits.u(1)
        bits.ue(), bits.ue(), bits.u(1)  # bit depths, qpprime bypass
        assert not bits.u(1), "scaling matrices are not parsed"
    bits.ue()  # log2_max_frame_num
    poc_type = bits.ue()
    if poc_type == 0:
        bits.ue()
    assert poc_type != 1, "picture order count type 1 is not parsed"
    bits.ue(), bits.u(1), bits.ue(), bits.ue()  # refs, gaps, width, height
    if not bits.u(1):  # frame_mbs_only
        bits.u(1)
    bits.u(1)  # direct_8x8_inference
    if bits.u(1):  # cropping
        [bits.ue() for _ in range(4)]
    vui = {}
    if not bits.u(1):
        return vui
    if bits.u(1) and bits.u(8) == 255:  # aspect_ratio_idc: Extended_SAR
        bits.u(32)
    if bits.u(1):  # overscan info
        bits.u(1)
    if bits.u(1):  # video signal type
        bits.u(3)
        vui["full_range"] = bits.u(1)
        if bits.u(1):
            vui["primaries"], vui["transfer"], vui["matrix"] = bits.u(8), bits.u(8), bits.u(8)
    if bits.u(1):
        vui["chroma_loc"] = (bits.ue(), bits.ue())  # top field, bottom field
    return vui


class _Bits:
    """Big-endian bit reader with Exp-Golomb codes, as H.264 headers are written."""

    def __init__(self, data: bytes):
        self.bits = "".join(f"{byte:08b}" for byte in data)
        self.pos = 0

    def u(self, n: int) -> int:
        value = int(self.bits[self.pos:self.pos + n], 2)
        self.pos += n
        return value

    def ue(self) -> int:
        zeros = 0
        while self.u(1) == 0:
            zeros += 1
        return (1 << zeros) - 1 + (self.u(zeros) if zeros else 0)
