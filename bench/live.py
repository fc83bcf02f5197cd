"""Live benchmark: does the ``live`` preset hold real time, and what does it cost in shake?

1. **Real time.** A generated 640x360, 30 fps clip of ``--seconds`` (default 60) is sent as
   MPEG-TS over UDP to 127.0.0.1 at its own pace (PyAV remuxing it, each packet at its time), and
   ``stabflow run live -i udp://...`` records it, in a process of its own: the frames written,
   the frames dropped (the run fell behind) and the latency it declares. Beside it, in this
   process, the same stream through :meth:`stabflow.Pipeline.frames` gives each frame's
   measured latency: from the moment its packet was sent to the moment it comes out stabilised
   (median and worst). Targets: no frame dropped, at most 0.5 s added.
2. **Rates.** ``stabflow run live --live`` on generated clips at 1280x720 and 1920x1080 read as
   fast as they decode: the frame rate it holds, against the clip's 30 fps.
3. **Shake.** On every shared clip (``../shared/clips``; skipped without it), the jitter
   (:func:`stabflow.metrics.jitter` of the neutral tracker's path) that ``live`` leaves,
   against the two-pass default's.

Run: ``.venv/bin/python bench/live.py [--seconds 60] [--out bench-out/live] [--clips DIR]``.
Prints the tables; exits 0 when the real-time targets hold, 1 otherwise.
"""

from __future__ import annotations

import argparse
import json
import socket
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path

import av

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))  # the working tree's stabflow, as bench/run.py sees it

from stabflow import Location, Pipeline  # noqa: E402
from stabflow.metrics import jitter, measure_video  # noqa: E402
from stabflow.synthetic import make_clip  # noqa: E402

MAX_LATENCY_S = 0.5
FPS = 30


def generated(out: Path, width: int, height: int, seconds: float) -> Path:
    """A shaky generated clip as MPEG-TS (H.264), made once per size and length."""
    path = out / f"gen_{width}x{height}_{seconds:g}s.ts"
    if path.exists():
        return path
    frames = round(seconds * FPS)
    clip = make_clip(width, height, frames, shake_px=3.0 * width / 160, shake_deg=1.0,
                     pan_px_per_frame=(width / 640, 0.0), objects=2, seed=1, fps=FPS)
    partial = path.with_suffix(".partial.ts")
    with av.open(str(partial), "w", format="mpegts") as container:
        stream = container.add_stream("libx264", rate=FPS)
        stream.width, stream.height, stream.pix_fmt = width, height, "yuv420p"
        # As a camera streams: no B-frames, no encoder lookahead, a key frame a second.
        stream.options = {"preset": "veryfast", "tune": "zerolatency", "crf": "20",
                          "g": str(FPS)}
        for index in range(frames):
            frame = av.VideoFrame.from_ndarray(clip.frame(index), format="bgr24")
            for packet in stream.encode(frame):
                container.mux(packet)
        for packet in stream.encode(None):
            container.mux(packet)
    partial.rename(path)
    return path


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def send(clip: Path, url: str, sent: dict, start: threading.Event) -> None:
    """Remux ``clip`` to ``url`` as MPEG-TS, each packet at its own time (real time); note in
    ``sent`` when each video packet (by pts) went out."""
    start.wait()
    with av.open(str(clip)) as source, \
            av.open(f"{url}?pkt_size=1316", "w", format="mpegts",
                    container_options={"flush_packets": "1", "max_delay": "0"}) as target:
        streams = {s.index: target.add_stream_from_template(s) for s in source.streams}
        began = time.perf_counter()
        for packet in source.demux():
            if packet.dts is None:
                continue
            time.sleep(max(0.0, began + float(packet.dts * packet.time_base) -
                           time.perf_counter()))
            video = packet.stream.type == "video"
            pts = packet.pts
            packet.stream = streams[packet.stream.index]
            target.mux(packet)
            if video:
                sent[pts] = time.perf_counter()


def recorded(clip: Path, out: Path) -> dict:
    """``stabflow run live`` recording the clip sent over UDP, in a process of its own: its
    JSON summary."""
    url = f"udp://127.0.0.1:{free_port()}"
    command = [sys.executable, "-m", "stabflow", "run", "live", "-i", url, "--input-option",
               "timeout=2000000", "-o", str(out / "recorded.mp4"), "--overwrite", "--json", "-q"]
    run = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    time.sleep(2.0)  # listening before anything is sent
    start = threading.Event()
    sender = threading.Thread(target=send, args=(clip, url, {}, start))
    sender.start()
    start.set()
    sender.join()
    out_text, err = run.communicate(timeout=600)
    if run.returncode != 0:
        raise SystemExit(f"stabflow failed: {err.decode().strip()}")
    return json.loads(out_text)


def latencies(clip: Path) -> list[float]:
    """Each frame's time from its packet's sending to its stabilised frame coming out of
    :meth:`Pipeline.frames` (seconds), the stream sent over UDP in real time."""
    url = f"udp://127.0.0.1:{free_port()}"
    sent: dict = {}
    start = threading.Event()
    sender = threading.Thread(target=send, args=(clip, url, sent, start))
    sender.start()
    waits = []
    threading.Timer(1.0, start.set).start()  # the receiver opens the port first
    source = Location.of(url, options={"timeout": "2000000"})
    for frame in Pipeline.from_yaml("live").frames(source):
        if frame.pts in sent:
            waits.append(time.perf_counter() - sent[frame.pts])
    sender.join()
    return waits


def rate(clip: Path, out: Path) -> dict:
    """``stabflow run live --live`` on ``clip`` as fast as it decodes: its JSON summary."""
    command = [sys.executable, "-m", "stabflow", "run", "live", "-i", str(clip), "--live",
               "-o", str(out / f"rate_{clip.stem}.mp4"), "--overwrite", "--json", "-q"]
    done = subprocess.run(command, capture_output=True, check=True)
    return json.loads(done.stdout)


def shake(clip: Path, out: Path, pipeline: str) -> float:
    """The jitter (px) ``pipeline`` leaves on ``clip`` (``live`` read as it comes)."""
    target = out / f"{clip.stem}_{pipeline}.mp4"
    extra = ["--live"] if pipeline == "live" else []
    subprocess.run([sys.executable, "-m", "stabflow", "run", pipeline, "-i", str(clip), *extra,
                    "-o", str(target), "--overwrite", "-q"], check=True)
    measured = measure_video(target)
    with av.open(str(clip)) as container:
        fps = float(container.streams.video[0].average_rate or FPS)
    return jitter(measured.centre_path, fps)[0]


REPORT = ROOT / "docs" / "live.md"
_lines: list[str] = []


def say(text: str = "") -> None:
    """Print a line of the report and keep it for :data:`REPORT`."""
    print(text, flush=True)
    _lines.append(text)


def _markdown(lines: list[str]) -> str:
    """The report's lines with a blank line around each table, as Markdown wants."""
    out: list[str] = []
    for line in "\n".join(lines).splitlines():
        table = line.startswith("|")
        if line and out and out[-1] and (out[-1].startswith("|") != table):
            out.append("")
        out.append(line)
    return "\n".join(out) + "\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--out", type=Path, default=ROOT / "bench-out" / "live")
    parser.add_argument("--clips", type=Path, default=ROOT.parent / "shared" / "clips")
    parser.add_argument("--report", type=Path, default=REPORT,
                        help=f"where the tables go (default {REPORT.relative_to(ROOT)})")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)

    clip = generated(args.out, 640, 360, args.seconds)
    summary = recorded(clip, args.out)
    waits = latencies(clip)
    expected = round(args.seconds * FPS)
    # After the first second (the demuxer probes the stream) and before the last frames, which
    # wait for the read timeout to learn that the stream has ended.
    steady = sorted(waits[FPS: len(waits) - summary["latency"] - 1])
    worst = steady[-1]
    ok = summary["dropped"] == 0 and summary["frames"] == expected and worst <= MAX_LATENCY_S
    say(f"live preset, 640x360 at {FPS} fps over UDP for {args.seconds:g} s:")
    say("| frames sent | written | dropped | declared latency | measured: first frame | "
          "median | 99 % | worst |")
    say("|---|---|---|---|---|---|---|---|")
    say(f"| {expected} | {summary['frames']} | {summary['dropped']} | {summary['latency']} "
          f"frames ({summary['latency_ms']:g} ms) | {1000 * waits[0]:.0f} ms | "
          f"{1000 * statistics.median(steady):.0f} ms | "
          f"{1000 * steady[int(0.99 * (len(steady) - 1))]:.0f} ms | {1000 * worst:.0f} ms |")
    say(f"target: no frame dropped, at most {1000 * MAX_LATENCY_S:.0f} ms added (after the first "
          f"second, before the stream's end): {'PASS' if ok else 'FAIL'}")

    say("\nrate the live preset holds (read as fast as it decodes, encoded with libx264):")
    say("| size | fps | × real time |")
    say("|---|---|---|")
    for width, height in ((640, 360), (1280, 720), (1920, 1080)):
        held = rate(generated(args.out, width, height, 10.0), args.out)
        say(f"| {width}x{height} | {held['fps']:.1f} | {held['fps'] / FPS:.2f} |")

    if args.clips.is_dir():
        say("\njitter left on the shared clips (px; neutral tracker), live against the "
            "two-pass default:")
        say("| clip | live | default | live / default |")
        say("|---|---|---|---|")
        for path in sorted(args.clips.iterdir()):
            if path.suffix.lower() not in (".mp4", ".avi", ".mkv", ".mov"):
                continue
            live, default = (shake(path, args.out, name) for name in ("live", "default"))
            say(f"| {path.stem} | {live:.2f} | {default:.2f} | {live / default:.2f} |")
    args.report.write_text("# Live benchmark\n\nWritten by `.venv/bin/python bench/live.py"
                           f"{' --seconds %g' % args.seconds if args.seconds != 60 else ''}` "
                           "(2 CPUs): the `live` preset on a UDP stream in real time, the rates "
                           "it holds, and the shake it leaves against the default.\n\n"
                           + _markdown(_lines))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
