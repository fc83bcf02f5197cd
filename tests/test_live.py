"""Live and streamed video: standard input and output, pipes, UDP on 127.0.0.1, what a
location is, the one pass a live input runs in, its latency, frames dropped when a run falls
behind, and Ctrl-C ending a recording that is kept."""

from __future__ import annotations

import io
import json
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from fractions import Fraction
from pathlib import Path

import av
import numpy as np
import pytest

from media import write_clip
from stabflow import Location, Pipeline
from stabflow import bus as messages
from stabflow.engine.pump import Pump, Queue
from stabflow.media import Frame, Picture

FRAMES = 60


@pytest.fixture(scope="module")
def stream_clip(tmp_path_factory) -> Path:
    """60 frames at 160x120, 30 fps, with an AAC tone, as MPEG-TS: what a live sender sends."""
    path = tmp_path_factory.mktemp("live") / "clip.ts"
    write_clip(path, n_frames=FRAMES, rate=30, vfr=False)
    return path


def decoded(data: bytes | Path) -> tuple[int, set[str]]:
    """The video frames an output holds, and its streams' kinds."""
    with av.open(io.BytesIO(data) if isinstance(data, bytes) else str(data)) as container:
        kinds = {stream.type for stream in container.streams}
        return sum(1 for _ in container.decode(video=0)), kinds


def stabflow_cli(*arguments: str, **popen) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "stabflow", *arguments],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, **popen)


def test_a_location_is_what_its_name_says(tmp_path):
    """``-`` and ``pipe:`` are standard input or output; a URL is never taken for a path (not
    even where a file of that name could be made); ``file:`` names a file; a FIFO is a pipe;
    only a regular file is read twice, and only a device or a UDP-borne stream runs at its own
    pace."""
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    found = {text: Location.of(text) for text in (
        "-", "pipe:", "udp://127.0.0.1:23000", "srt://127.0.0.1:9000?mode=listener",
        "http://127.0.0.1/clip.mp4", f"file:{tmp_path / 'a.mp4'}", str(fifo),
        str(tmp_path / "b.mp4"))}
    assert [location.kind for location in found.values()] == [
        "standard", "standard", "url", "url", "url", "file", "pipe", "file"]
    assert [location.rereadable for location in found.values()] == [
        False, False, False, False, False, True, False, True]
    assert [location.realtime for location in found.values()] == [
        False, False, True, True, False, False, False, False]
    assert found[f"file:{tmp_path / 'a.mp4'}"].path == tmp_path / "a.mp4"
    assert Location.of(tmp_path / "b.mp4", live=True).rereadable is False
    with pytest.raises(TypeError, match="is a url, not a file system path"):
        os.fspath(found["udp://127.0.0.1:23000"])


def test_standard_input_to_standard_output_keeps_every_frame_and_the_audio(stream_clip):
    """``cat clip.ts | stabflow run live -i - -o - --format mpegts | reader``: the video comes
    out on stdout, every frame and the audio with it; the summary goes to stderr."""
    run = stabflow_cli("run", "live", "-i", "-", "-o", "-", "--format", "mpegts",
                       stdin=subprocess.PIPE)
    out, err = run.communicate(stream_clip.read_bytes(), timeout=120)
    assert run.returncode == 0, err.decode()
    assert decoded(out) == (FRAMES, {"video", "audio"})
    lines = err.decode().splitlines()
    assert re.fullmatch(r"note: -: live, one pass: each frame is encoded 11 frames \(36\d"
                        r"(\.\d)? ms\) after it arrives", lines[0]), lines[0]
    assert lines[-1].startswith(f"{FRAMES} frames in ") and lines[-1].endswith(" -> -")


def test_a_pipe_that_closes_early_ends_the_run_with_what_came(stream_clip, tmp_path):
    """Half a stream, then the writer closes its end: the frames that came are stabilised
    into a complete, playable file, and the run succeeds."""
    data = stream_clip.read_bytes()
    run = stabflow_cli("run", "live", "-i", "-", "-o", str(tmp_path / "out.mp4"),
                       stdin=subprocess.PIPE)
    _, err = run.communicate(data[: len(data) // 2], timeout=120)
    assert run.returncode == 0, err.decode()
    frames, kinds = decoded(tmp_path / "out.mp4")
    assert 10 < frames < FRAMES and "video" in kinds


def test_a_udp_stream_is_stabilised_into_a_file(stream_clip, tmp_path):
    """MPEG-TS sent over UDP to 127.0.0.1 (PyAV as the sender, remuxing the clip): every frame
    arrives and is stabilised; the stream ends where nothing comes for the read timeout."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    url = f"udp://127.0.0.1:{port}"
    result, bus = {}, messages.Bus()
    warnings = []
    bus.subscribe(warnings.append, messages.Warning)

    def receive():
        source = Location.of(url, options={"timeout": "1000000"})
        result["summary"] = Pipeline.from_yaml("live").run(source, tmp_path / "out.mp4",
                                                           bus=bus)

    receiver = threading.Thread(target=receive)
    receiver.start()
    time.sleep(1.0)  # listening before anything is sent (UDP keeps nothing for later)
    with av.open(str(stream_clip)) as clip, \
            av.open(f"{url}?pkt_size=1316", "w", format="mpegts") as sent:
        streams = {s.index: sent.add_stream_from_template(s) for s in clip.streams}
        started = time.perf_counter()
        for packet in clip.demux():
            if packet.dts is None:
                continue
            due = float(packet.dts * packet.time_base)
            time.sleep(max(0.0, started + due - time.perf_counter()))  # in real time, 30 fps
            packet.stream = streams[packet.stream.index]
            sent.mux(packet)
    receiver.join(timeout=60)
    summary = result["summary"]
    assert (summary.frames, summary.dropped) == (FRAMES, 0)
    # Sent in real time, a frame waits for the 10 or 11 after it to come (about the declared
    # 0.37 s) before it goes to the encoder; the last ones wait for the read timeout too.
    declared = summary.latency_ms
    assert 0.7 * declared < summary.latency_measured["mean"] < declared + 250
    assert decoded(tmp_path / "out.mp4")[0] == FRAMES
    assert any("the stream ended at frame" in w.text for w in warnings)


def test_the_default_runs_on_a_pipe_in_one_pass_its_zoom_streamed(stream_clip, tmp_path):
    """The default's adaptive zoom plans ahead only as far as the zoom can rise in (its
    budget at zoom_rate): on a pipe it runs in one pass, no frame showing a border, with the
    latency it declares."""
    run = stabflow_cli("run", "-i", "-", "-o", str(tmp_path / "out.mp4"), "--json",
                       stdin=subprocess.PIPE)
    out, err = run.communicate(stream_clip.read_bytes(), timeout=120)
    assert run.returncode == 0, err.decode()
    summary = json.loads(out)
    assert summary["frames"] == FRAMES and summary["border"]["max"] == 0.0
    assert summary["crop"]["max"] > 0.0 and summary["latency"] is not None
    assert f"each frame is encoded {summary['latency']} frames" in err.decode()
    assert decoded(tmp_path / "out.mp4")[0] == FRAMES


def test_a_pipeline_that_needs_the_whole_clip_refuses_a_live_input(stream_clip, tmp_path):
    """A smoother over the whole path (window: null) cannot run on a pipe: one line saying so
    and what to run instead, before any output."""
    run = stabflow_cli("run", "-i", "-", "-o", str(tmp_path / "out.mp4"), "--set",
                       "smoother.window=null", stdin=subprocess.PIPE)
    _, err = run.communicate(stream_clip.read_bytes(), timeout=120)
    assert run.returncode == 2
    assert err.decode().splitlines()[-1] == (
        "stabflow: error: -: is read once, as it comes, but smoother stage 'kalman' (plugin "
        "'kalman') needs the whole clip before the first frame is rendered; run the 'live' "
        "preset, or a pipeline of one pass (a smoother with a window, a compensator with "
        "framing: window or none)")
    assert list(tmp_path.iterdir()) == []


def test_a_streamed_adaptive_zoom_is_the_planned_one(tmp_path):
    """Planned over a live stream, one frame at a time with the compensator's lookahead of
    warps ahead, the adaptive zoom is the one a two-pass run gives, which is the envelope
    defined over the whole clip, frame for frame."""
    from chain_support import zoom_envelope
    from stabflow.geometry import RigidTransform
    from stabflow.media import VideoStream
    from stabflow.stage import Caps
    from stabflow.warping import needed_zoom
    from stabflow_plugins.warp import WarpCompensator

    video = VideoStream(160, 120, Fraction(30), Fraction(1, 30), "yuv420p", 200)
    rng = np.random.default_rng(0)
    shifts = np.convolve(rng.normal(size=200) * 6, np.ones(5) / 5, mode="same")
    warps = [RigidTransform(rotation=0.01 * np.sin(i / 9), translation=(dx, dx / 2))
             for i, dx in enumerate(shifts)]
    picture = Picture([np.zeros((120, 160), np.uint8)] * 3, [(1, 1), (0.5, 0.5), (0.5, 0.5)],
                      160, 120, [16.0, 128.0, 128.0])
    picture.planes[1] = np.zeros((60, 80), np.uint8)
    picture.planes[2] = np.zeros((60, 80), np.uint8)

    def zooms(live: bool) -> list[float]:
        stage = WarpCompensator(framing="adaptive", max_crop=0.1)
        seen = []
        stage.post = lambda message: seen.append(message.data["zoom"]) \
            if "zoom" in getattr(message, "data", {}) else None
        stage.start(Caps(video, live=live))
        ahead = stage.lookahead if live else len(warps)
        for index, warp in enumerate(warps):
            stage.plan(warp)
            if index >= ahead:
                stage.compensate(picture, warps[index - ahead])
        stage.planned()
        for warp in warps[max(0, len(warps) - ahead):]:
            stage.compensate(picture, warp)
        return seen

    live, planned = zooms(True), zooms(False)
    assert len(live) == len(planned) == 200 and max(planned) > 1.02
    np.testing.assert_allclose(live, planned, rtol=1e-6)
    needed = needed_zoom(np.stack([w.params for w in warps]), 160, 120)
    np.testing.assert_allclose(live, zoom_envelope(needed, 0.1, 0.05 / 30), rtol=1e-6)


def test_standard_output_needs_a_container(stream_clip):
    run = stabflow_cli("run", "live", "-i", str(stream_clip), "-o", "-")
    out, err = run.communicate(timeout=60)
    assert run.returncode == 2 and out == b""
    assert err.decode().strip() == ("stabflow: error: output '-': standard output has no name "
                                    "to choose a container by; give one with --format or "
                                    "stages.sink.container (mpegts, matroska, ...)")


def test_each_frame_waits_for_the_declared_latency_and_no_longer(stream_clip):
    """An open binary stream, read once: each stabilised frame comes out once the smoother's
    10 future frames are analysed, never more than the declared 11 (it releases 2 at a time)
    and the queues between the run's threads after."""
    analysed = []
    bus = messages.Bus()
    bus.subscribe(lambda m: analysed.append(m.frame) if m.source == "motion" else None,
                  messages.StageData)
    notes, progress = [], []
    bus.subscribe(notes.append, messages.Note)
    bus.subscribe(progress.append, messages.Progress)
    waits = []
    with open(stream_clip, "rb") as stream:
        for frame in Pipeline.from_yaml("live").frames(stream, bus=bus):
            waits.append(max(analysed) - frame.index)
    assert len(waits) == FRAMES
    steady = waits[: FRAMES - 11]  # the last ones come out at the end of the input
    assert min(steady) >= 10 and max(steady) <= 11 + 8
    # The progress line shows a rate and the latency; a live input has no end to count to.
    assert {(p.phase, p.total) for p in progress} == {("live", None)}
    assert len(progress) == FRAMES and 360 < progress[-1].latency_ms < 370
    assert len(notes) == 1 and re.fullmatch(
        rf"{re.escape(str(stream_clip))}: live, one pass: each frame is encoded 11 frames "
        r"\(36\d(\.\d)? ms\) after it arrives", notes[0].text), notes


def test_a_live_input_ahead_of_the_run_drops_frames_and_numbers_the_rest_on():
    """A source that does not wait (a camera, UDP) is never kept waiting: a frame that finds
    the queue full is dropped and counted; those after it are numbered on without a gap."""
    dropped = []
    picture = Picture([np.zeros((2, 2), np.uint8)], [(1.0, 1.0)], 2, 2, [0.0])
    frames = (Frame(index, index, None, picture) for index in range(40))
    pump = Pump(frames, Queue(2, 1 << 30), "decode", behind=dropped.append)
    kept = []
    for frame in pump:
        kept.append(frame)
        time.sleep(0.01)  # the run is slower than the source
    assert len(kept) + len(dropped) == 40 and len(dropped) > 10
    assert [frame.index for frame in kept] == list(range(len(kept)))
    assert [frame.pts for frame in kept] == sorted(frame.pts for frame in kept)


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_ctrl_c_ends_a_live_recording_and_keeps_it(stream_clip, tmp_path, signum):
    """Ctrl-C (or SIGTERM) while a live input is being recorded: the input ends there, the
    frames that came are written into a complete, playable file, and the run succeeds."""
    data = stream_clip.read_bytes()
    run = stabflow_cli("run", "live", "-i", "-", "-o", str(tmp_path / "rec.mp4"),
                       stdin=subprocess.PIPE)
    run.stdin.write(data[: 2 * len(data) // 3])
    run.stdin.flush()
    time.sleep(4.0)  # started, and the frames sent so far read
    run.send_signal(signum)
    time.sleep(0.5)
    run.stdin.write(data[2 * len(data) // 3:])  # what comes after the stop is not recorded
    run.stdin.close()
    run.stdin = None
    out, err = run.communicate(timeout=60)
    assert run.returncode == 0, err.decode()
    assert f"note: {signal.Signals(signum).name} ended the live input; what came before it " \
           "was written" in err.decode()
    frames, _ = decoded(tmp_path / "rec.mp4")
    assert 10 < frames < FRAMES
    assert [p.name for p in tmp_path.iterdir()] == ["rec.mp4"]


def test_a_url_that_cannot_be_opened_is_one_line_naming_it(tmp_path):
    """Nothing listens there: the URL is named as given (never resolved as a path)."""
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]  # closed again: a port nothing listens on
    url = f"http://127.0.0.1:{port}/clip.ts"
    run = stabflow_cli("run", "live", "-i", url, "-o", str(tmp_path / "out.mp4"))
    _, err = run.communicate(timeout=60)
    lines = err.decode().splitlines()
    assert run.returncode == 1 and len(lines) == 1
    assert lines[0].startswith(f"stabflow: error: {url}: cannot be opened (")
    assert list(tmp_path.iterdir()) == []


def test_a_stream_is_sent_to_a_url_and_to_a_fifo(stream_clip, tmp_path):
    """-o udp://... --format mpegts: a receiver on 127.0.0.1 gets every frame; -o FIFO: a
    reader on the other end gets them all too."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    got = {}

    def receive(name, target):
        got[name] = 0
        with av.open(target, options={"timeout": "3000000"}) as container:
            try:
                for _ in container.decode(video=0):
                    got[name] += 1
            except av.error.OSError:  # UDP: nothing more within the timeout, the end
                pass

    receiver = threading.Thread(target=receive, args=("udp", f"udp://127.0.0.1:{port}"))
    receiver.start()
    time.sleep(0.5)
    sent = stabflow_cli("run", "live", "-i", str(stream_clip), "--live", "-o",
                        f"udp://127.0.0.1:{port}?pkt_size=1316", "--format", "mpegts")
    _, err = sent.communicate(timeout=120)
    assert sent.returncode == 0, err.decode()
    receiver.join(timeout=30)

    fifo = tmp_path / "out.ts"
    os.mkfifo(fifo)
    reader = threading.Thread(target=receive, args=("fifo", str(fifo)))
    reader.start()
    written = stabflow_cli("run", "live", "-i", str(stream_clip), "-o", str(fifo), "--live")
    _, err = written.communicate(timeout=120)
    assert written.returncode == 0, err.decode()
    reader.join(timeout=30)
    assert got == {"udp": FRAMES, "fifo": FRAMES}


@pytest.mark.parametrize("preset, latency", [("fast", 19), ("live", 0)])
def test_causal_alone_leaves_a_preset_waiting_only_for_its_zoom(preset, latency, stream_clip,
                                                                tmp_path):
    """``--set smoother.mode=causal`` on its own (the presets' fixed-lag window is dropped with
    a note, not refused): the smoother waits for no frame; ``fast``'s zoom still looks 19
    frames ahead, ``live``'s is fixed."""
    summary = Pipeline.from_yaml(preset, overrides=["smoother.mode=causal"]).run(
        Location.of(stream_clip, live=True), tmp_path / "out.mp4")
    assert (summary.frames, summary.latency) == (FRAMES, latency)


def test_a_fifo_is_read_as_it_comes(stream_clip, tmp_path):
    """A FIFO (as ``<(cat clip.ts)`` gives) is read once, in one pass, every frame kept."""
    fifo = tmp_path / "in.ts"
    os.mkfifo(fifo)
    feeder = threading.Thread(target=lambda: fifo.write_bytes(stream_clip.read_bytes()))
    feeder.start()
    summary = Pipeline.from_yaml("live").run(str(fifo), tmp_path / "out.mp4")
    feeder.join()
    assert summary.frames == FRAMES and summary.latency == 11
    assert decoded(tmp_path / "out.mp4")[0] == FRAMES


def test_a_live_input_the_memory_cannot_hold_in_one_pass_is_refused(stream_clip, tmp_path):
    """One pass holds the smoother's lookahead and the framing's: where analysis.memory holds
    fewer of the frames, one line says how many and what to raise, before any output."""
    run = stabflow_cli("run", "-i", "-", "-o", str(tmp_path / "out.mp4"), "--set",
                       "analysis.memory=1", stdin=subprocess.PIPE)
    _, err = run.communicate(stream_clip.read_bytes(), timeout=120)
    assert run.returncode == 2
    assert re.fullmatch(r"stabflow: error: -: is read once, as it comes, in one pass, which "
                        r"holds \d+ of its frames \(the smoother's lookahead \d+, the framing's "
                        r"and fill's \d+\): more than analysis.memory \(1 MiB\) allows; raise "
                        r"it, or run the 'live' preset", err.decode().splitlines()[-1])
    assert list(tmp_path.iterdir()) == []


def test_a_reader_that_closes_standard_output_early_stops_the_run_with_one_line(stream_clip):
    """``stabflow run ... -o - | head -c 1000``: the reader leaves; one line says so."""
    run = stabflow_cli("run", "live", "-i", str(stream_clip), "--live", "-o", "-", "--format",
                       "mpegts", "-q")
    run.stdout.read(1000)
    run.stdout.close()
    run.stdout = None
    _, err = run.communicate(timeout=60)
    assert run.returncode == 1
    assert err.decode().splitlines() == [
        "stabflow: error: -: the reader at the other end closed it (broken pipe); stopped "
        "writing"]


def test_the_input_format_and_options_reach_the_demuxer(stream_clip, tmp_path):
    """--input-format names the demuxer, as ffmpeg's -f before -i does: the right one reads the
    clip, one that does not exist is one line naming the input."""
    ok = stabflow_cli("run", "live", "-i", str(stream_clip), "--input-format", "mpegts",
                      "--input-option", "probesize=5000000", "-o", str(tmp_path / "a.mp4"))
    _, err = ok.communicate(timeout=60)
    assert ok.returncode == 0, err.decode()
    bad = stabflow_cli("run", "live", "-i", str(stream_clip), "--input-format", "nosuchdemuxer",
                       "-o", str(tmp_path / "b.mp4"))
    _, err = bad.communicate(timeout=60)
    assert bad.returncode == 1
    assert err.decode().splitlines()[-1].startswith(f"stabflow: error: {stream_clip}: ")
    assert not (tmp_path / "b.mp4").exists()


def test_dev_stdout_is_standard_output_and_keeps_the_summary_off_it(stream_clip):
    """``-o /dev/stdout`` is standard output too: the video only there, the summary on
    stderr."""
    run = stabflow_cli("run", "live", "-i", str(stream_clip), "--live", "-o", "/dev/stdout",
                       "--format", "mpegts")
    out, err = run.communicate(timeout=120)
    assert run.returncode == 0, err.decode()
    assert decoded(out) == (FRAMES, {"video", "audio"})
    assert err.decode().splitlines()[-1].endswith("-> /dev/stdout")


def test_stop_from_python_ends_a_live_input_and_keeps_what_came(stream_clip, tmp_path):
    """``run(..., stop=event)`` on a live input: the input ends at the next frame once the event
    is set, and the run finishes with the frames that came (a file's run writes nothing)."""
    fifo = tmp_path / "in.ts"
    os.mkfifo(fifo)
    data = stream_clip.read_bytes()
    stop = threading.Event()

    def feed():
        with open(fifo, "wb") as pipe:
            pipe.write(data[: len(data) // 2])
            pipe.flush()
            time.sleep(3.0)
            stop.set()
            time.sleep(0.5)
            pipe.write(data[len(data) // 2:])

    feeder = threading.Thread(target=feed)
    feeder.start()
    summary = Pipeline.from_yaml("live").run(str(fifo), tmp_path / "out.mp4", stop=stop)
    feeder.join()
    assert 10 < summary.frames < FRAMES
    assert decoded(tmp_path / "out.mp4")[0] == summary.frames
