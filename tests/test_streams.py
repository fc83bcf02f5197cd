"""Source and sink are swappable on their own: the real runner with the default analysis between
a numpy source and a list sink, and each of them paired with the PyAV stage of the other kind.
They meet only through the stream description (:class:`stabflow.InputStreams`) and frames."""

from pathlib import Path

import av
import cv2
import numpy as np
import pytest

import stabflow
from media import h264_vui, probe
from stabflow.synthetic import make_clip, trajectory_error

ARRAY_STAGES = Path(__file__).parent / "array_stages.py"
# The tripod chain: the camera is meant to be still, so the output holds frame 0's view.
HOLD_STILL = {"smoother": {"name": "kalman", "model_x": "zero", "model_y": "zero",
                           "model_theta": "zero"},
              "compensator": "warp", "fill": "keep"}


@pytest.fixture(scope="module")
def shaken():
    """A still textured scene shaken by known translations (4 px RMS, no roll), 30 frames."""
    return make_clip(160, 120, 30, shake_px=4.0, shake_deg=0.0, seed=3)


def as_array(clip, layout: str) -> np.ndarray:
    if layout == "gray":
        return np.array([cv2.cvtColor(f, cv2.COLOR_BGR2GRAY) for f in clip.frames()])
    ycrcb = [cv2.cvtColor(f, cv2.COLOR_BGR2YCrCb) for f in clip.frames()]
    return np.array([[f[:, :, 0], f[:, :, 2], f[:, :, 1]] for f in ycrcb])  # Y, Cb, Cr planes


def run(source: Path, target: Path, stages: dict):
    pipeline = stabflow.Pipeline.from_dict({"plugins": [str(ARRAY_STAGES)],
                                            "stages": {**HOLD_STILL, **stages}})
    return pipeline.run(source, target)


def centre_motion(frames: np.ndarray) -> float:
    """Mean absolute grey-level change between consecutive frames, away from the borders."""
    centre = frames[:, 30:90, 40:120].astype(float)
    return float(np.abs(np.diff(centre, axis=0)).mean())


@pytest.mark.parametrize("layout", ["gray", "yuv444p"])
def test_an_array_source_into_a_list_sink_is_stabilized(tmp_path, shaken, layout):
    frames = as_array(shaken, layout)
    np.save(tmp_path / "in.npy", frames)
    summary = run(tmp_path / "in.npy", tmp_path / "out.npy", {"source": "npy", "sink": "frames"})
    assert summary.frames == len(shaken)
    px, _ = trajectory_error(summary.path, shaken.poses)
    assert px < 0.5  # the known shake is recovered, full-resolution px RMS
    out, luma = np.load(tmp_path / "out.npy"), frames if layout == "gray" else frames[:, 0]
    assert out.shape == luma.shape and out.dtype == np.uint8
    assert centre_motion(out) < 0.2 * centre_motion(luma)
    assert [p.name for p in tmp_path.iterdir() if ".partial" in p.name] == []


def test_an_array_source_into_the_av_sink_writes_a_tagged_file(tmp_path, shaken):
    frames = as_array(shaken, "yuv444p")
    np.save(tmp_path / "in.npy", frames)
    summary = run(tmp_path / "in.npy", tmp_path / "out.mp4",
                  {"source": {"name": "npy", "subsample": True}})
    after = probe(tmp_path / "out.mp4")
    assert summary.frames == len(after["pts"]) == len(shaken)
    assert after["pts"] == pytest.approx(np.arange(len(shaken)) / 25)
    assert after["pix_fmt"] == "yuv420p"
    with av.open(str(tmp_path / "out.mp4")) as container:
        ctx = container.streams.video[0].codec_context
        assert (ctx.color_range, ctx.colorspace, ctx.color_primaries, ctx.color_trc) == \
            (1, 1, 1, 1)  # tv, bt709: as the npy source says
    # and chroma sited top left (H.264 numbers locations from 0: FFmpeg's topleft, 3, is 2)
    assert h264_vui(tmp_path / "out.mp4")["chroma_loc"] == (2, 2)


def test_the_av_source_into_a_list_sink_gives_every_frame(tmp_path, clip):
    summary = run(clip, tmp_path / "out.npy", {"sink": "frames"})
    out = np.load(tmp_path / "out.npy")
    assert summary.frames == len(out) == len(probe(clip)["pts"])
    assert out.shape[1:] == (120, 160)
