"""The SDK's bridge to PyAV: pictures and frames built from an ``av.VideoFrame`` as the av source
reads them, and turned back into arrays as PyAV's ``to_ndarray`` gives them, so a user can feed
the analysis from PyAV and read ``pipeline.frames()`` without touching planes."""

from fractions import Fraction

import av
import numpy as np
import pytest

import stabflow
from conftest import TEST_STAGES
from media import only_named_plugins, require_encoders, textured_frames, write_clip  # noqa: F401
from stabflow import Frame, Picture


def yuv_frame(pts: int = 7) -> av.VideoFrame:
    image = next(textured_frames(1))
    frame = av.VideoFrame.from_ndarray(image, format="bgr24").reformat(format="yuv420p")
    frame.pts, frame.time_base = pts, Fraction(1, 1000)
    return frame


def test_a_pyav_frame_becomes_a_picture_in_its_own_planar_format():
    native = yuv_frame()
    picture = Picture.from_av(native)
    assert picture.pix_fmt == "yuv420p" and picture.depth == 8
    assert [plane.shape for plane in picture.planes] == [(120, 160), (60, 80), (60, 80)]
    assert picture.scales == [(1.0, 1.0), (0.5, 0.5), (0.5, 0.5)]
    assert picture.black == [16, 128, 128]  # limited range
    assert np.array_equal(picture.planes[0], native.to_ndarray()[:120])  # PyAV stacks Y, U, V


def test_to_ndarray_gives_what_pyav_gives():
    native = yuv_frame()
    picture = Picture.from_av(native)
    rgb = picture.to_ndarray(format="rgb24")
    assert rgb.shape == (120, 160, 3) and rgb.dtype == np.uint8
    assert np.array_equal(rgb, native.to_ndarray(format="rgb24"))
    assert np.array_equal(picture.to_ndarray(), native.to_ndarray())  # its own format
    assert picture.to_ndarray(format="gray", width=80, height=60).shape == (60, 80)


def test_rgb_frames_are_read_planar_without_loss():
    image = next(textured_frames(1))[:, :, ::-1].copy()
    picture = Picture.from_av(av.VideoFrame.from_ndarray(image, format="rgb24"))
    assert picture.pix_fmt == "gbrp" and picture.black == [0, 0, 0]
    assert np.array_equal(picture.to_ndarray(format="rgb24"), image)


def test_deep_frames_keep_their_bits():
    native = yuv_frame().reformat(format="yuv420p10le")
    picture = Picture.from_av(native)
    assert picture.pix_fmt == "yuv420p10le" and picture.depth == 10
    assert picture.planes[0].dtype == np.uint16 and picture.black == [64, 512, 512]
    assert np.array_equal(picture.to_ndarray(format="rgb48le"),
                          native.to_ndarray(format="rgb48le"))


def test_a_frame_from_pyav_keeps_its_timing():
    frame = Frame.from_av(yuv_frame(pts=40), 3)
    assert (frame.index, frame.pts, frame.time_base) == (3, 40, Fraction(1, 1000))
    assert frame.picture.pix_fmt == "yuv420p"
    assert frame.to_ndarray(format="rgb24").shape == (120, 160, 3)


def test_a_picture_of_unknown_format_says_so():
    picture = Picture([np.zeros((120, 160), np.uint8)], [(1.0, 1.0)], 160, 120, [0])
    assert picture.pix_fmt is None
    with pytest.raises(ValueError, match="pixel format is unknown"):
        picture.to_ndarray(format="rgb24")


def test_the_analysis_steps_on_frames_decoded_with_pyav(tmp_path, write_pipeline):
    """What the docs show: decode with PyAV, measure the motion with the pipeline's analysis
    stages (the test chain's grid tracker): the clip pans 1 px right and 0.5 px down a frame."""
    source = tmp_path / "in.mp4"
    write_clip(source, n_frames=6, audio=None)
    pipeline = stabflow.Pipeline.from_yaml(write_pipeline())
    chain = stabflow.Chain.from_pipeline(pipeline)
    chain.start(pipeline.probe(source))
    with av.open(str(source)) as container:
        steps = [chain.step(chain.proxy(stabflow.Frame.from_av(frame, i)))
                 for i, frame in enumerate(container.decode(video=0))]
    assert len(steps) == 6
    assert steps[-1].pose.params[:2, 2] == pytest.approx([5.0, 2.5], abs=0.2)


def test_pipeline_frames_turn_into_rgb_arrays(clip, write_pipeline):
    pipeline = stabflow.Pipeline.from_yaml(write_pipeline(
        plugins=[str(TEST_STAGES), "stabflow_plugins.av"]))
    arrays = [frame.to_ndarray(format="rgb24") for frame in pipeline.frames(clip)]
    assert len(arrays) == 24
    assert all(array.shape == (120, 160, 3) and array.dtype == np.uint8 for array in arrays)


@pytest.mark.parametrize("source, codec, chosen", [
    ("gbrp", "libx264", "yuv420p"),  # no RGB in the encoder: 4:2:0, as players want
    ("gbrp10le", "libx264", "yuv420p10le"),  # and no bits lost
    ("gbrp", "libx265", "gbrp"),  # RGB kept where the encoder takes it
    ("yuv444p", "libx264", "yuv444p"),  # YUV kept as it is
    ("gray", "libx264", "gray"),
])
def test_the_encoder_is_given_the_nearest_format_it_takes(source, codec, chosen):
    from stabflow.pixels import best_pix_fmt

    require_encoders(codec)
    assert best_pix_fmt(source, av.Codec(codec, "w")) == chosen
