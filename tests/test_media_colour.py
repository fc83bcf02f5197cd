"""How the output is to be shown is the input's, as a plain ffmpeg transcode keeps it: colour
range, matrix, primaries and transfer, sample aspect ratio and field order, on every pixel
format path (kept as is, converted YUV to YUV, RGB kept or converted to YUV, 10-bit). Read
back from the output's stream and codec context, where ffprobe reads them."""

from fractions import Fraction

import av
import numpy as np
import pytest

from media import only_named_plugins, require_encoders, stabilizer, write_clip  # noqa: F401

BT709_TV = {"color_range": 1, "colorspace": 1, "color_primaries": 1, "color_trc": 1}
BT470BG_PC = {"color_range": 2, "colorspace": 5, "color_primaries": 5, "color_trc": 6}
BT2020_PQ_TV = {"color_range": 1, "colorspace": 9, "color_primaries": 9, "color_trc": 16}
RGB_PC = {"color_range": 2, "colorspace": 0}  # gbr: the samples are R, G, B


@pytest.fixture
def stabilize(write_pipeline):
    """The test chain asking for no correction, so output pictures equal input pictures."""
    return stabilizer(write_pipeline, smoother="identity")


def described(path) -> dict:
    """What ffprobe reports of the video: pix_fmt, colour tags, SAR, field order."""
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        ctx = stream.codec_context
        return {"pix_fmt": ctx.format.name, "color_range": ctx.color_range,
                "colorspace": ctx.colorspace, "color_primaries": ctx.color_primaries,
                "color_trc": ctx.color_trc, "sample_aspect_ratio": stream.sample_aspect_ratio,
                "field_order": ctx.field_order}


def ramps(n: int = 12, width: int = 160, height: int = 120):
    """BGR frames of smooth colour ramps: converted by the wrong matrix or range, their colours
    are off by several levels on average (chroma resampling costs less than one)."""
    y, x = np.mgrid[0:height, 0:width]
    image = np.stack([40 + 180 * x / width, 30 + 200 * y / height, 220 - 180 * x / width], -1)
    for _ in range(n):
        yield image.astype(np.uint8)


def rgb_frames(path) -> np.ndarray:
    """The decoded pictures as RGB, converted by the output's own colour tags."""
    with av.open(str(path)) as container:
        return np.array([f.to_ndarray(format="rgb24") for f in container.decode(video=0)],
                        dtype=float)


@pytest.mark.parametrize("source, target, pix_fmt, tags", [
    ("mp4", "mp4", "yuv420p", BT709_TV),
    ("mkv", "mkv", "yuv420p", BT709_TV),
    ("mp4", "mkv", "yuvj420p", BT470BG_PC),
    ("mkv", "mp4", "yuv420p10le", BT2020_PQ_TV),
])
def test_colour_tags_are_carried(tmp_path, stabilize, source, target, pix_fmt, tags):
    write_clip(tmp_path / f"in.{source}", pix_fmt=pix_fmt, tags=tags, audio=None)
    stabilize(tmp_path / f"in.{source}", tmp_path / f"out.{target}")
    after = described(tmp_path / f"out.{target}")
    assert after["pix_fmt"] == pix_fmt
    assert {key: after[key] for key in tags} == tags


def assert_same_colours(output, source) -> None:
    """Mean absolute RGB difference: a wrong matrix or range costs five levels or more."""
    assert np.abs(rgb_frames(output) - rgb_frames(source)).mean() < 1.5


def test_a_yuv_to_yuv_conversion_keeps_the_tags_and_the_colours(tmp_path, stabilize):
    write_clip(tmp_path / "in.mp4", tags=BT709_TV, audio=None, n_frames=12, frames=ramps())
    stabilize(tmp_path / "in.mp4", tmp_path / "out.mp4", pix_fmt="yuv444p", crf=0)
    after = described(tmp_path / "out.mp4")
    assert after["pix_fmt"] == "yuv444p"
    assert {key: after[key] for key in BT709_TV} == BT709_TV
    assert_same_colours(tmp_path / "out.mp4", tmp_path / "in.mp4")


@pytest.mark.parametrize("container", ["mp4", "mkv"])
def test_the_sample_aspect_ratio_is_carried(tmp_path, stabilize, container):
    source = tmp_path / f"in.{container}"
    write_clip(source, tags={"sample_aspect_ratio": Fraction(4, 3)}, audio=None)
    assert described(source)["sample_aspect_ratio"] == Fraction(4, 3)
    stabilize(source, tmp_path / f"out.{container}")
    assert described(tmp_path / f"out.{container}")["sample_aspect_ratio"] == Fraction(4, 3)


def test_the_field_order_is_carried_where_the_container_stores_it(tmp_path, stabilize):
    """Matroska stores the field order; libx264 codes the warped pictures progressive, as a
    plain ffmpeg transcode does, so mp4 (which keeps only the bitstream's) reads progressive."""
    source = tmp_path / "in.mkv"
    write_clip(source, tags={"field_order": 2}, audio=None)  # tt: top field first
    assert described(source)["field_order"] == 2
    stabilize(source, tmp_path / "out.mkv")
    assert described(tmp_path / "out.mkv")["field_order"] == 2


def test_rgb_input_stays_rgb_where_the_encoder_takes_it(tmp_path, stabilize):
    require_encoders("libx264rgb", "libx265")
    source = tmp_path / "in.mkv"
    write_clip(source, codec="libx264rgb", pix_fmt="rgb24", audio=None)
    assert described(source)["pix_fmt"] == "gbrp"  # what the h264 decoder makes of RGB
    summary = stabilize(source, tmp_path / "out.mkv", codec="libx265",
                        options={"x265-params": "log-level=error:lossless=1"})
    after = described(tmp_path / "out.mkv")
    assert after["pix_fmt"] == "gbrp"
    assert (after["color_range"], after["colorspace"]) == (2, 0)
    assert np.array_equal(rgb_frames(tmp_path / "out.mkv"), rgb_frames(source))
    assert not summary.warnings


@pytest.mark.parametrize("container, codec", [("mkv", "libx264rgb"), ("mov", "png")])
def test_rgb_input_an_encoder_takes_only_as_yuv_is_converted_tagged_and_said(tmp_path,
                                                                              stabilize,
                                                                              container, codec):
    """Planar (libx264rgb decodes as gbrp) and packed (png: rgb24) RGB alike."""
    require_encoders(codec)
    source = tmp_path / f"in.{container}"
    write_clip(source, codec=codec, pix_fmt="rgb24", audio=None, tags=RGB_PC, n_frames=12,
               frames=ramps())
    summary = stabilize(source, tmp_path / "out.mp4", crf=0)
    after = described(tmp_path / "out.mp4")
    assert after["pix_fmt"] == "yuv420p"  # 4:2:0, as players want (ffmpeg picks 4:4:4)
    assert (after["color_range"], after["colorspace"]) == (1, 1)  # bt709 tv: as converted
    assert_same_colours(tmp_path / "out.mp4", source)
    assert any("gbrp" in w and "yuv420p" in w and "libx264" in w for w in summary.warnings)
