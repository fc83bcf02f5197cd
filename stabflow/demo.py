"""``make demo``: stabilize a generated shaky clip whose shake is known, and show how well.

Writes ``shaky.mp4`` (textured scene, shake in translation and roll, moving foreground objects,
a 440 Hz tone), ``stable.mp4`` (the default pipeline's result), ``side_by_side.mp4`` and
``path.png``, and prints the recovered-motion error against the known shake.
"""

from __future__ import annotations

import argparse
from fractions import Fraction
from pathlib import Path

import av
import numpy as np

from .engine.pipeline import Pipeline
from .synthetic import SyntheticClip, make_clip, trajectory_error


def write_clip(path: Path, clip: SyntheticClip, tone_hz: float = 440.0) -> None:
    """Encode the clip's frames as h264 with an AAC tone as long as the video."""
    rate = Fraction(clip.fps).limit_denominator(1001)
    with av.open(str(path), "w") as out:
        video = out.add_stream("libx264", rate=rate, options={"crf": "16", "preset": "fast"})
        video.width, video.height, video.pix_fmt = clip.width, clip.height, "yuv420p"
        audio = out.add_stream("aac", rate=48000)
        audio.layout = "mono"
        for image in clip.frames():
            for packet in video.encode(av.VideoFrame.from_ndarray(image, format="bgr24")):
                out.mux(packet)
        for packet in video.encode(None):
            out.mux(packet)
        total = int(48000 * len(clip) / clip.fps)
        for start in range(0, total, 1024):
            t = np.arange(start, min(start + 1024, total)) / 48000
            frame = av.AudioFrame.from_ndarray(
                (0.2 * np.sin(2 * np.pi * tone_hz * t)).astype(np.float32)[None], format="fltp",
                layout="mono")
            frame.sample_rate, frame.pts = 48000, start
            for packet in audio.encode(frame):
                out.mux(packet)
        for packet in audio.encode(None):
            out.mux(packet)


def write_side_by_side(left: Path, right: Path, target: Path) -> None:
    """Input and output next to each other, for looking at."""
    with av.open(str(left)) as a, av.open(str(right)) as b, av.open(str(target), "w") as out:
        stream_a = a.streams.video[0]
        video = out.add_stream("libx264", rate=stream_a.average_rate, options={"crf": "20"})
        video.width = stream_a.codec_context.width * 2
        video.height = stream_a.codec_context.height
        video.pix_fmt = "yuv420p"
        for fa, fb in zip(a.decode(video=0), b.decode(video=0)):
            both = np.hstack([fa.to_ndarray(format="bgr24"), fb.to_ndarray(format="bgr24")])
            for packet in video.encode(av.VideoFrame.from_ndarray(both, format="bgr24")):
                out.mux(packet)
        for packet in video.encode(None):
            out.mux(packet)


def plot_path(clip: SyntheticClip, path: np.ndarray, desired: np.ndarray, target: Path) -> bool:
    """True camera path, the one stabflow measured, and the smoothed one it rendered."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return False
    figure, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    for axis, index, label in zip(axes, range(3), ("x (px)", "y (px)", "θ (deg)")):
        scale = np.degrees(1) if index == 2 else 1
        axis.plot(clip.poses[:, index] * scale, label="true", lw=2, alpha=0.5)
        axis.plot(path[:, index] * scale, label="measured", lw=1)
        axis.plot(desired[:, index] * scale, label="desired (smoothed)", lw=1.5)
        axis.set_ylabel(label)
    axes[0].legend(loc="upper left")
    axes[-1].set_xlabel("frame")
    figure.tight_layout()
    figure.savefig(target, dpi=80)
    plt.close(figure)
    return True


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("demo-out"))
    parser.add_argument("--frames", type=int, default=120)
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)

    clip = make_clip(640, 360, args.frames, shake_px=5.0, shake_deg=1.0,
                     pan_px_per_frame=(1.5, 0.0), objects=2, object_area=0.2, seed=7)
    shaky, stable = args.out / "shaky.mp4", args.out / "stable.mp4"
    write_clip(shaky, clip)
    print(f"generated {shaky}: {clip.width}x{clip.height}, {len(clip)} frames, known shake "
          f"5 px and 1.0° RMS on a 1.5 px/frame pan, 2 moving objects, a 440 Hz tone")

    summary = Pipeline.from_yaml(None).run(shaky, stable, overwrite=True)
    print(f"stabilized with the default pipeline: {summary.line()}")
    write_side_by_side(shaky, stable, args.out / "side_by_side.mp4")
    plotted = plot_path(clip, summary.path, summary.desired, args.out / "path.png")

    px, deg = trajectory_error(summary.path, clip.poses)
    steps = np.diff(summary.path, axis=0) - np.diff(clip.poses, axis=0)
    print(f"recovered camera path vs known shake: {px:.3f} px RMS, {deg:.4f}° RMS over "
          f"{len(clip)} frames (per-frame motion: {np.sqrt((steps[:, :2] ** 2).sum(1).mean()):.3f}"
          f" px, {np.degrees(np.sqrt((steps[:, 2] ** 2).mean())):.4f}° RMS)")
    print(f"wrote {stable}, {args.out / 'side_by_side.mp4'}"
          + (f", {args.out / 'path.png'}" if plotted else ""))


if __name__ == "__main__":
    main()
