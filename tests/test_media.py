"""Media handling of the PyAV source and sink, checked on real files read back with PyAV:
codecs, containers and pixel formats in and out, encoder settings (checked at validation),
sizes and time bases an encoder cannot take as they are, stream copy and transcode, timing,
rotation, metadata, bit depth, cut files, identical bytes run to run, and the
temporary-file-then-rename output."""

import re
import subprocess
import sys
from fractions import Fraction
from pathlib import Path

import av
import numpy as np
import pytest

import stabflow
from conftest import TEST_STAGES
from media import (SUBTITLES, leftovers, only_named_plugins, probe, require_encoders,  # noqa: F401
                   stabilizer, write_clip)
from stabflow.errors import ConfigError, MediaError, StabflowError, UsageError

ONE_FRAME = 0.05  # the longest frame step write_clip uses (it alternates 50 ms and 33 ms)
AAC_FRAME = 1024  # samples of AAC priming / padding a transcode may add
STABFLOW = str(Path(sys.executable).parent / "stabflow")


@pytest.fixture
def stabilize(write_pipeline):
    return stabilizer(write_pipeline)


def cues(packets: list[bytes]) -> list[bytes]:
    """Subtitle packets that carry text (mov_text muxers add empty two-byte gap fillers)."""
    return [data for data in packets if data.strip(b"\0")]


def assert_same_timing(source: dict, output: dict) -> None:
    assert len(output["pts"]) == len(source["pts"])
    assert output["pts"] == pytest.approx(source["pts"], abs=1e-3)
    assert abs(output["duration"] - source["duration"]) <= ONE_FRAME


# -- decoding: whatever FFmpeg reads ----------------------------------------------------------

@pytest.mark.parametrize("container, codec, pix_fmt, audio", [
    ("mp4", "libx264", "yuv420p", "aac"),
    ("mkv", "libx265", "yuv420p", "aac"),
    ("avi", "mpeg4", "yuv420p", "libmp3lame"),
    ("avi", "msmpeg4v2", "yuv420p", "pcm_mulaw"),
    ("avi", "msmpeg4", "yuv420p", None),
    ("mov", "mjpeg", "yuvj420p", "aac"),
    ("webm", "libvpx-vp9", "yuv420p", "libopus"),
    ("mkv", "libvpx-vp9", "yuv420p", "libopus"),
])
def test_every_container_and_codec_ffmpeg_reads_is_stabilized(tmp_path, stabilize, container,
                                                               codec, pix_fmt, audio):
    require_encoders(codec, audio)
    source = tmp_path / f"in.{container}"
    write_clip(source, codec=codec, pix_fmt=pix_fmt, audio=audio, audio_rate=16000)
    stabilize(source, tmp_path / "out.mkv")
    before, after = probe(source), probe(tmp_path / "out.mkv")
    assert after["video_codec"] == "h264"
    assert (after["width"], after["height"], after["pix_fmt"]) == (160, 120, pix_fmt)
    assert [kind for kind, _ in after["streams"]] == [kind for kind, _ in before["streams"]]
    assert_same_timing(before, after)


# -- encoding settings ------------------------------------------------------------------------

def test_codec_pix_fmt_crf_and_preset_are_applied(tmp_path, clip, stabilize):
    require_encoders("libx265")
    stabilize(clip, tmp_path / "out.mkv", codec="libx265", pix_fmt="yuv444p", crf=30,
              preset="ultrafast", options={"x265-params": "log-level=error"})
    after = probe(tmp_path / "out.mkv")
    assert (after["video_codec"], after["pix_fmt"]) == ("hevc", "yuv444p")
    assert (after["width"], after["height"]) == (160, 120)


def test_raw_options_reach_the_encoder(tmp_path, clip, stabilize):
    stabilize(clip, tmp_path / "out.mp4", options={"x264-params": "keyint=6:min-keyint=6"})
    with av.open(str(tmp_path / "out.mp4")) as container:
        packets = [p for p in container.demux(video=0) if p.size]
        keyframes = sum(p.is_keyframe for p in packets)
        first = bytes(packets[0])
    assert b"keyint=6" in first  # x264 writes its settings into the stream
    assert keyframes == 4  # 24 frames, a keyframe every 6


def test_x264_threads_like_ffmpeg_by_frames_not_slices(tmp_path, clip, stabilize):
    stabilize(clip, tmp_path / "out.mp4", codec="libx264")
    with av.open(str(tmp_path / "out.mp4")) as container:
        first = bytes(next(p for p in container.demux(video=0) if p.size))
    settings = re.search(rb"x264 - core .*? - (.*?)\x00", first, re.S).group(1)
    assert b"sliced_threads=0" in settings  # ffmpeg's default; PyAV's would be 1


@pytest.mark.parametrize("container", ["mp4", "mov"])
def test_hevc_in_mp4_and_mov_is_tagged_hvc1_as_players_want(tmp_path, clip, stabilize, container):
    require_encoders("libx265")
    output = tmp_path / f"out.{container}"
    stabilize(clip, output, codec="libx265", preset="ultrafast")
    with av.open(str(output)) as written:
        ctx = written.streams.video[0].codec_context
        assert (ctx.name, ctx.codec_tag) == ("hevc", "hvc1")
        assert len(list(written.decode(video=0))) == 24


def test_x265_stays_quiet_unless_its_own_log_level_is_set(tmp_path, write_pipeline):
    """x265 logs to stderr by itself (banner, settings, statistics): -q must print nothing, and
    the user's x265-params log-level is kept."""
    require_encoders("libx265")
    source = tmp_path / "in.mp4"
    write_clip(source, n_frames=8, audio=None)
    pipeline = write_pipeline(plugins=[str(TEST_STAGES), "stabflow_plugins.av"])

    def run(*settings):
        return subprocess.run([STABFLOW, "run", str(pipeline), "-i", str(source), "-o",
                               str(tmp_path / "out.mp4"), "--overwrite", "-q", "--set",
                               "sink.codec=libx265", *settings], capture_output=True, text=True)

    quiet = run()
    assert (quiet.returncode, quiet.stderr) == (0, "")
    asked = run("--set", "sink.options={x265-params: log-level=info}")
    assert asked.returncode == 0 and "x265 [info]" in asked.stderr


def test_bitrate_replaces_crf(tmp_path, clip, stabilize):
    stabilize(clip, tmp_path / "out.mp4", bitrate="200k")
    with av.open(str(tmp_path / "out.mp4")) as container:
        first = bytes(next(p for p in container.demux(video=0) if p.size))
    assert b"rc=abr" in first and b"bitrate=200" in first


@pytest.mark.parametrize("settings, message", [
    ({"options": {"no_such_knob": 1}},
     "stages.sink.options.no_such_knob: encoder 'libx264' has no such option"),
    ({"codec": "mpeg4", "crf": 20}, "stages.sink.crf: encoder 'mpeg4' has no crf option"),
    ({"pix_fmt": "rgb24"}, "stages.sink.pix_fmt: 'libx264' cannot encode 'rgb24'"),
    ({"codec": "no_such_encoder"}, "stages.sink.codec: no encoder 'no_such_encoder'"),
    ({"crf": 20, "bitrate": "2M"}, "stages.sink.bitrate: cannot be combined with crf"),
    ({"bitrate": "fast"}, "stages.sink.bitrate: expected a number such as 4M"),
    ({"container": "no_such_muxer"}, "stages.sink.container: no muxer 'no_such_muxer'"),
])
def test_encoder_settings_are_checked_before_any_media_is_opened(tmp_path, clip, stabilize,
                                                                 settings, message):
    with pytest.raises(ConfigError, match=re.escape(message)):
        stabilize(clip, tmp_path / "out.mp4", **settings)
    assert list(tmp_path.iterdir()) == [tmp_path / "pipeline.yaml"]


@pytest.mark.parametrize("setting, message", [
    ("sink.preset=superfast2", "stages.sink.preset: encoder 'libx264' refused 'superfast2' "
                               "(Error setting preset/tune superfast2/(null).)"),
    ("sink.options.tune=notatune", "stages.sink.options.tune: encoder 'libx264' refused "
                                   "'notatune'"),
    ("sink.options.preset=warp-speed", "stages.sink.options.preset: encoder 'libx264' refused "
                                       "'warp-speed'"),
    ("sink.container=webm,sink.codec=libx264", "stages.sink.codec: webm cannot hold 'libx264' "
                                               "video"),
])
def test_what_the_encoder_and_container_refuse_fails_validation(write_pipeline, setting, message):
    pipeline = write_pipeline(plugins=[str(TEST_STAGES), "stabflow_plugins.av"])
    with pytest.raises(ConfigError, match=re.escape(message)):
        stabflow.Pipeline.from_yaml(pipeline, overrides=setting.split(","))


def test_an_encoder_taking_only_full_range_gets_it(tmp_path, clip, stabilize):
    """mjpeg takes only full-range YUV: the limited-range input is converted, as ffmpeg does."""
    stabilize(clip, tmp_path / "out.mp4", codec="mjpeg", crf=None, preset=None)
    with av.open(str(tmp_path / "out.mp4")) as container:
        ctx = container.streams.video[0].codec_context
        assert (ctx.name, ctx.format.name, ctx.color_range) == ("mjpeg", "yuvj420p", 2)
        assert len(list(container.decode(video=0))) == 24


def test_a_target_without_a_known_container_is_named_as_given(tmp_path, clip):
    pipeline = stabflow.Pipeline.from_yaml(None)
    with pytest.raises(StabflowError, match=re.escape(
            f"output '{tmp_path / 'out.xyz'}': FFmpeg has no container for extension .xyz; "
            "set stages.sink.container")):
        pipeline.run(clip, tmp_path / "out.xyz")
    assert leftovers(tmp_path) == [] and not (tmp_path / "out.xyz").exists()


@pytest.mark.parametrize("name, codec, message", [
    ("noext", None, "FFmpeg has no container for a name without extension; set "
                    "stages.sink.container"),
    ("out.xyz", None, "FFmpeg has no container for extension .xyz; set stages.sink.container"),
    ("out.webm", "libx264", "webm cannot hold 'libx264' video; set stages.sink.container"),
])
def test_an_output_the_sink_cannot_write_is_refused_before_any_media(tmp_path, name, codec,
                                                                      message):
    from stabflow_plugins.av.sink import AvSink

    sink = AvSink(codec=codec) if codec else AvSink()
    with pytest.raises(UsageError, match=re.escape(f"output '{tmp_path / name}': {message}")) \
            as refused:
        sink.check_output(tmp_path / name)
    assert refused.value.exit_code == 2 and list(tmp_path.iterdir()) == []


def test_an_output_named_with_its_container_or_set_one_is_accepted(tmp_path):
    from stabflow_plugins.av.sink import AvSink

    AvSink().check_output(tmp_path / "out.mp4")
    AvSink(container="matroska").check_output(tmp_path / "noext")
    AvSink(container="matroska").check_output(tmp_path / "out.webm")  # the container decides
    assert list(tmp_path.iterdir()) == []  # nothing opened, nothing written


def test_the_codec_follows_the_container_unless_one_is_named(tmp_path, clip, stabilize):
    """No codec named: H.264 in mp4, mkv and MPEG-TS, VP9 in webm. One named that the container
    cannot hold is refused, naming both."""
    require_encoders("libvpx-vp9")
    for name, codec in (("out.mp4", "h264"), ("out.mkv", "h264"), ("out.ts", "h264"),
                        ("out.webm", "vp9")):
        stabilize(clip, tmp_path / name, codec=None, crf=40)
        assert probe(tmp_path / name)["video_codec"] == codec, name
    with pytest.raises(StabflowError, match=r"bad\.webm': webm cannot hold 'libx264' video; "
                       r"set stages\.sink\.container"):
        stabilize(clip, tmp_path / "bad.webm", codec="libx264")


@pytest.mark.parametrize("codec, pix_fmt", [("libx264", "yuv420p10le"), ("libx264", "yuv444p"),
                                            ("mjpeg", "yuvj420p"), ("libx264", "yuv422p10le")])
def test_output_keeps_the_sources_pixel_format_and_bit_depth(tmp_path, stabilize, codec, pix_fmt):
    source = tmp_path / "in.mkv"
    write_clip(source, codec=codec, pix_fmt=pix_fmt)
    stabilize(source, tmp_path / "out.mkv")
    after = probe(tmp_path / "out.mkv")
    assert (after["video_codec"], after["pix_fmt"]) == ("h264", pix_fmt)
    assert len(after["pts"]) == 24


# -- sizes and time bases the encoder cannot take as they are -----------------------------------

@pytest.mark.parametrize("size, pix_fmt, odd_size, coded, warning", [
    ((641, 359), None, "pad", (642, 360),
     "641x359: yuv420p needs even width and height; padded to 642x360"),
    ((161, 121), None, "pad", (162, 122),
     "161x121: yuv420p needs even width and height; padded to 162x122"),
    ((641, 359), None, "crop", (640, 358),
     "641x359: yuv420p needs even width and height; cropped to 640x358"),
    ((161, 121), "yuv422p", "pad", (162, 121), "161x121: yuv422p needs an even width; "
                                               "padded to 162x121"),
])
def test_odd_sizes_are_padded_or_cropped_once_and_said(tmp_path, write_pipeline, size, pix_fmt,
                                                       odd_size, coded, warning):
    source = tmp_path / "in.mkv"
    write_clip(source, n_frames=12, width=size[0], height=size[1], codec="mpeg4")
    unmoved = stabilizer(write_pipeline, smoother="identity")
    summary = unmoved(source, tmp_path / "out.mp4", odd_size=odd_size, pix_fmt=pix_fmt, crf=0)
    assert summary.warnings == [warning]
    before, after = probe(source), probe(tmp_path / "out.mp4")
    assert (after["width"], after["height"]) == coded and len(after["frames"]) == 12
    width, height = min(size[0], coded[0]), min(size[1], coded[1])
    for picture, original in zip(after["frames"], before["frames"]):  # luma, coded losslessly
        assert np.array_equal(picture[:height, :width], original[:height, :width])
        if odd_size == "pad":  # the added column and row repeat the last ones
            assert np.array_equal(picture[:, width:], np.repeat(picture[:, width - 1:width],
                                                                coded[0] - width, axis=1))
            assert np.array_equal(picture[height:], np.repeat(picture[height - 1:height],
                                                              coded[1] - height, axis=0))


def test_an_encoder_limit_no_adaptation_lifts_is_named(tmp_path, monkeypatch):
    from stabflow_plugins.av import encoder
    from stabflow_plugins.av.sink import AvSink

    sink = AvSink()
    monkeypatch.setattr(encoder, "refusal", lambda *args: "refused anyway")  # every retry
    streams = stabflow.InputStreams(stabflow.VideoStream(641, 359, Fraction(25), Fraction(1, 25),
                                                         "yuv420p"))
    with pytest.raises(MediaError, match=re.escape(
            "stages.sink: encoder 'libx264' refused 641x359 yuv420p; yuv420p needs even width "
            "and height (width not divisible by 2 (641x359); see stages.sink.options")):
        sink.open(tmp_path / "out.mp4", streams)


def test_mpeg4_gets_a_time_base_it_can_code_and_keeps_the_timing(tmp_path, stabilize):
    source = tmp_path / "in.ts"  # MPEG-TS: 1/90000, beyond MPEG-4 part 2's 16-bit limit
    write_clip(source)
    with av.open(str(source)) as container:
        assert container.streams.video[0].time_base == Fraction(1, 90000)
    stabilize(source, tmp_path / "out.mp4", codec="mpeg4", crf=None)
    before, after = probe(source), probe(tmp_path / "out.mp4")
    assert after["video_codec"] == "mpeg4"
    assert_same_timing(before, after)


def palette_frames(n: int = 24, width: int = 160, height: int = 120):
    """pal8 frames: a moving pattern of indices into a palette of saturated colours."""
    palette = np.zeros((256, 4), np.uint8)
    palette[:, 0], palette[:, 1], palette[:, 2], palette[:, 3] = (
        np.arange(256), 255 - np.arange(256), 128, 255)  # B, G, R, A
    y, x = np.mgrid[0:height, 0:width]
    for i in range(n):
        frame = av.VideoFrame(width, height, "pal8")
        indices = np.frombuffer(frame.planes[0], np.uint8).reshape(height, -1)
        indices[:, :width] = (x + y + 3 * i) % 256
        frame.planes[1].update(palette.tobytes())
        yield frame


@pytest.mark.parametrize("pix_fmt, planar", [("nv12", "yuv420p"), ("yuyv422", "yuv422p"),
                                             ("rgb24", "yuv420p"), ("pal8", "yuv420p")])
def test_packed_formats_keep_their_subsampling(tmp_path, stabilize, pix_fmt, planar):
    """Packed, semi-planar and palette input is warped in the planar format of the same kind
    and subsampling; RGB, which libx264 cannot take, becomes 4:2:0 (what players take)."""
    source = tmp_path / "in.nut"
    write_clip(source, codec="rawvideo", pix_fmt=pix_fmt, audio=None,
               frames=palette_frames() if pix_fmt == "pal8" else None)
    assert probe(source)["pix_fmt"] == pix_fmt
    stabilize(source, tmp_path / "out.mkv")
    assert probe(tmp_path / "out.mkv")["pix_fmt"] == planar


@pytest.mark.parametrize("name, codec, pix_fmt, frames", [("in.png", "png", "rgb24", 1),
                                                          ("in.gif", "gif", "rgb8", 6)])
def test_png_and_gif_become_4_2_0_unless_asked_or_the_encoder_takes_rgb(tmp_path, stabilize,
                                                                         name, codec, pix_fmt,
                                                                         frames):
    """H.264 High 4:4:4, which ffmpeg makes of RGB, is refused by many players."""
    source = tmp_path / name
    write_clip(source, codec=codec, pix_fmt=pix_fmt, n_frames=frames, audio=None, vfr=False)
    summary = stabilize(source, tmp_path / "out.mp4")
    after = probe(tmp_path / "out.mp4")
    assert (after["video_codec"], after["pix_fmt"], len(after["pts"])) == \
        ("h264", "yuv420p", frames)
    assert any("takes no RGB; converted to yuv420p" in w for w in summary.warnings)
    stabilize(source, tmp_path / "asked.mp4", pix_fmt="yuv444p")
    assert probe(tmp_path / "asked.mp4")["pix_fmt"] == "yuv444p"
    require_encoders("libx264rgb")
    stabilize(source, tmp_path / "rgb.mkv", codec="libx264rgb")
    assert probe(tmp_path / "rgb.mkv")["pix_fmt"] == "gbrp"


# -- other streams: copied, else transcoded -----------------------------------------------------

@pytest.mark.parametrize("container, codec", [("mp4", "libx264"), ("mkv", "libx264"),
                                              ("mov", "libx264"), ("avi", "mpeg4")])
def test_audio_is_copied_packet_for_packet_and_timing_kept(tmp_path, stabilize, container, codec):
    source = tmp_path / f"in.{container}"
    write_clip(source, codec=codec)
    stabilize(source, tmp_path / f"out.{container}", codec=codec,
              **({"crf": None} if codec == "mpeg4" else {}))
    before, after = probe(source), probe(tmp_path / f"out.{container}")
    assert after["audio_packets"] == before["audio_packets"]
    assert (after["audio_samples"], after["audio_start"]) == (before["audio_samples"],
                                                              before["audio_start"])
    assert_same_timing(before, after)


@pytest.mark.parametrize("container", ["mp4", "mkv", "mov"])
def test_subtitles_are_copied(tmp_path, stabilize, container):
    source = tmp_path / f"in.{container}"
    write_clip(source, subtitles=True)
    stabilize(source, tmp_path / f"out.{container}")
    before, after = probe(source), probe(tmp_path / f"out.{container}")
    assert [kind for kind, _ in after["streams"]] == ["video", "audio", "subtitle"]
    assert cues(after["subtitle_packets"]) == cues(before["subtitle_packets"])
    assert [cue.decode()[-len(text):] for cue, text in
            zip(cues(after["subtitle_packets"]), SUBTITLES)] == list(SUBTITLES)


def test_subtitles_a_container_cannot_hold_are_dropped_with_a_warning(tmp_path, stabilize):
    source = tmp_path / "in.mkv"
    write_clip(source, subtitles=True)
    summary = stabilize(source, tmp_path / "out.mp4")
    assert [kind for kind, _ in probe(tmp_path / "out.mp4")["streams"]] == ["video", "audio"]
    assert any("subtitle stream #2" in w and "dropped" in w for w in summary.warnings)


@pytest.mark.parametrize("container, audio, rate, target, why", [
    ("avi", "pcm_mulaw", 8000, "mp4", "cannot be stored in mp4"),
    ("avi", "pcm_alaw", 8000, "mkv", "cannot be stored in matroska"),
    ("avi", "libmp3lame", 8000, "mp4", "mp4 refused a copy"),  # mp3 below 16 kHz
])
def test_audio_the_container_rejects_is_transcoded_to_aac_in_sync(tmp_path, stabilize, container,
                                                                  audio, rate, target, why):
    require_encoders(audio)
    source = tmp_path / f"in.{container}"
    write_clip(source, codec="mpeg4", audio=audio, audio_rate=rate)
    summary = stabilize(source, tmp_path / f"out.{target}", codec="mpeg4", crf=None)
    before, after = probe(source), probe(tmp_path / f"out.{target}")
    assert ("audio", "aac") in after["streams"]
    assert any(why in w and "transcoding to aac" in w for w in summary.warnings)
    # Same rate and start; the count may differ only by the codecs' priming and padding.
    assert after["audio_rate"] == before["audio_rate"]
    assert after["audio_start"] == pytest.approx(before["audio_start"], abs=1e-3)
    assert abs(after["audio_samples"] - before["audio_samples"]) <= 2 * AAC_FRAME * rate // 8000
    assert_same_timing(before, after)


# -- timing, rotation, metadata ---------------------------------------------------------------

def test_variable_frame_rate_pts_and_duration_survive(tmp_path, clip, stabilize):
    stabilize(clip, tmp_path / "out.mp4")
    before, after = probe(clip), probe(tmp_path / "out.mp4")
    assert len(set(round(b - a, 3) for a, b in zip(after["pts"], after["pts"][1:]))) == 2
    assert_same_timing(before, after)


@pytest.mark.parametrize("repeated", [(10, 20), tuple(range(1, 30, 2))],
                         ids=["two", "every-other"])
@pytest.mark.parametrize("container", ["mkv", "mp4"])
def test_repeated_timestamps_cost_no_picture(tmp_path, stabilize, repeated, container):
    """A variable-rate clip whose pictures repeat the timestamp before them: every decoded
    picture is kept (each moved one tick after the one before), said in one warning."""
    pts = [40 * i for i in range(30)]
    for index in repeated:
        pts[index] = pts[index - 1]
    source = tmp_path / "in.mkv"
    write_clip(source, n_frames=30, pts_ms=pts)
    assert len(probe(source)["pts"]) == 30
    summary = stabilize(source, tmp_path / f"out.{container}")
    after = probe(tmp_path / f"out.{container}")
    assert summary.frames == len(after["pts"]) == 30
    assert np.diff(after["pts"]).min() > 0
    said = [w for w in summary.warnings if "did not advance" in w]
    assert len(said) == 1 and said[0].startswith(f"{source}: {len(repeated)} pictures had")


@pytest.mark.parametrize("container", ["mp4", "mov", "mkv"])
def test_display_rotation_is_carried_once(tmp_path, stabilize, container):
    source = tmp_path / f"in.{container}"
    write_clip(source, rotation=90)
    assert probe(source)["rotation"] == 90
    stabilize(source, tmp_path / f"out.{container}")
    after = probe(tmp_path / f"out.{container}")
    assert after["rotation"] == 90
    assert (after["width"], after["height"]) == (160, 120)  # coded size: frames not turned


@pytest.mark.parametrize("container", ["mp4", "mkv"])
def test_container_metadata_is_copied(tmp_path, stabilize, container):
    source = tmp_path / f"in.{container}"
    tags = {"title": "holiday", "comment": "shaky", "artist": "me"}
    write_clip(source, metadata=tags)
    stabilize(source, tmp_path / f"out.{container}")
    metadata = {key.lower(): value for key, value in probe(tmp_path / f"out.{container}")
                ["metadata"].items()}
    assert tags.items() <= metadata.items()


@pytest.mark.parametrize("container, codec", [("avi", "mpeg4"), ("mkv", "libx264")])
def test_a_file_cut_in_half_keeps_what_decodes_and_warns(tmp_path, stabilize, container, codec):
    full = tmp_path / f"full.{container}"
    write_clip(full, n_frames=48, codec=codec, vfr=False)
    source = tmp_path / f"cut.{container}"
    source.write_bytes(full.read_bytes()[: full.stat().st_size // 2])
    decodable = probe(source)["pts"]
    assert 0 < len(decodable) < 40
    summary = stabilize(source, tmp_path / f"out.{container}", codec=codec,
                        **({"crf": None} if codec == "mpeg4" else {}))
    assert any(str(source) in w and "truncated" in w for w in summary.warnings)
    assert summary.frames == len(decodable)
    assert probe(tmp_path / f"out.{container}")["pts"] == pytest.approx(decodable, abs=1e-3)


@pytest.mark.parametrize("container, codec", [("avi", "mpeg4"), ("mkv", "libx264"),
                                              ("mp4", "libx264")])
def test_a_whole_file_reads_without_warnings(tmp_path, stabilize, container, codec):
    source = tmp_path / f"in.{container}"
    write_clip(source, codec=codec)
    summary = stabilize(source, tmp_path / f"out.{container}", codec=codec,
                        **({"crf": None} if codec == "mpeg4" else {}))
    assert summary.warnings == []


def test_a_one_frame_video_is_stabilized(tmp_path, stabilize):
    source = tmp_path / "in.mp4"
    write_clip(source, n_frames=1)
    summary = stabilize(source, tmp_path / "out.mp4")
    assert summary.frames == 1 and len(probe(tmp_path / "out.mp4")["pts"]) == 1


# -- the output file ----------------------------------------------------------------------------

def test_output_appears_only_complete_and_no_partial_file_remains(tmp_path, clip, stabilize,
                                                                   monkeypatch):
    from stabflow_plugins.av.writer import AvWriter

    seen = []
    write = AvWriter.write

    def spy(self, frame):
        seen.append(sorted(p.name for p in tmp_path.iterdir() if p.suffix == ".mp4"))
        write(self, frame)

    monkeypatch.setattr(AvWriter, "write", spy)
    stabilize(clip, tmp_path / "out.mp4")
    assert seen and all(names and "out.mp4" not in names for names in seen)
    assert all(".partial" in name for names in seen for name in names)
    assert leftovers(tmp_path) == [] and (tmp_path / "out.mp4").is_file()


def test_a_failed_encode_leaves_neither_output_nor_partial_file(tmp_path, clip, stabilize,
                                                                monkeypatch):
    from stabflow_plugins.av.writer import AvWriter

    def fail(self, frame):
        if frame.index == 5:
            raise av.error.InvalidDataError(1094995529, "disk on fire")
        return write(self, frame)

    write = AvWriter.write
    monkeypatch.setattr(AvWriter, "write", fail)
    with pytest.raises(MediaError, match="sink stage 'av'.*disk on fire"):
        stabilize(clip, tmp_path / "out.mp4")
    assert not (tmp_path / "out.mp4").exists() and leftovers(tmp_path) == []


def test_ts_files_joined_with_cat_are_read_as_one_timeline(tmp_path, stabilize):
    """MPEG-TS segments concatenated byte for byte restart their clock; as ffmpeg, the second
    one is read on after the first instead of taken for pictures going back in time."""
    parts = [tmp_path / "a.ts", tmp_path / "b.ts"]
    for part in parts:
        write_clip(part, n_frames=24)
    joined = tmp_path / "joined.ts"
    joined.write_bytes(b"".join(part.read_bytes() for part in parts))
    single = stabilize(parts[0], tmp_path / "single.mp4")  # one segment: read as it is
    assert single.warnings == [] and probe(tmp_path / "single.mp4")["pts"] == pytest.approx(
        probe(parts[0])["pts"], abs=1e-3)
    summary = stabilize(joined, tmp_path / "out.mp4")
    out, part = probe(tmp_path / "out.mp4"), probe(parts[0])
    assert summary.frames == len(out["pts"]) == 48
    steps = np.diff(out["pts"])
    assert steps.min() > 0 and steps[23] == pytest.approx(np.diff(part["pts"]).mean(), abs=0.02)
    assert len(out["audio_packets"]) == 2 * len(part["audio_packets"])
    jumps = [warning for warning in summary.warnings if "timestamps jump" in warning]
    assert len(jumps) == 1 and jumps[0].startswith(f"{joined}: ")
    assert not [warning for warning in summary.warnings if "did not advance" in warning]


@pytest.mark.parametrize("container", ["mp4", "mkv"])
def test_the_same_input_and_pipeline_give_the_same_bytes(tmp_path, clip, stabilize, container):
    """What the README promises with one encoder thread (Matroska writes a random SegmentUID
    unless told to be bitexact)."""
    stabilize(clip, tmp_path / f"a.{container}", threads=1)
    stabilize(clip, tmp_path / f"b.{container}", threads=1)
    assert (tmp_path / f"a.{container}").read_bytes() == (tmp_path / f"b.{container}").read_bytes()


def test_a_gif_gets_a_palette_of_each_picture_s_own_and_no_audio(tmp_path, clip, stabilize):
    """.gif: the gif encoder (the container's), each picture with a palette of its own, closer
    to the picture than the fixed rgb8 table (``sink.pix_fmt: rgb8``) and in colour (the
    encoder also takes grey); the audio, which gif cannot hold, dropped with a warning."""

    def frames(path: Path) -> list[np.ndarray]:
        with av.open(str(path)) as container:
            assert path.suffix != ".gif" or [s.type for s in container.streams] == ["video"]
            return [f.to_ndarray(format="rgb24").astype(int) for f in container.decode(video=0)]

    summary = stabilize(clip, tmp_path / "out.gif", codec=None, crf=None, preset=None)
    assert any("gif holds no audio: dropped" in text for text in summary.warnings)
    stabilize(clip, tmp_path / "fixed.gif", codec=None, crf=None, preset=None, pix_fmt="rgb8")
    stabilize(clip, tmp_path / "ref.mkv", codec=None, crf=1)
    paletted, fixed, reference = (frames(tmp_path / name)
                                  for name in ("out.gif", "fixed.gif", "ref.mkv"))
    assert len(paletted) == len(fixed) == 24
    error = lambda frames: np.mean([np.abs(a - b).mean()  # noqa: E731
                                    for a, b in zip(frames, reference)])
    assert error(paletted) < 0.8 * error(fixed)  # 11.6 against 17.5 levels
    assert np.abs(paletted[5][..., 0] - paletted[5][..., 2]).mean() > 5, "colours survive"
