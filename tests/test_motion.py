"""Motion files: analyse once, render again with any smoother; vid.stab's .trf imported."""

import json
import shutil
from fractions import Fraction
from pathlib import Path
import subprocess

import numpy as np
import pytest
from click.testing import CliRunner

from media import probe, write_clip
from stabflow import Pipeline, motion as motions
from stabflow.cli import main
from stabflow.errors import MediaError
from stabflow.synthetic import make_clip, motion_error

#: vidstabdetect's text format, made by hand for a 160x120 clip of 8 frames (its comments say
#: what it holds), so the import is tested where no ffmpeg with vid.stab is installed.
PAN_TRF = Path(__file__).parent / "data" / "pan.trf"


@pytest.fixture(scope="module")
def shaky(tmp_path_factory):
    clip = make_clip(320, 240, 30, shake_px=3.0, shake_deg=0.5, pan_px_per_frame=(1.0, 0.0),
                     seed=21)
    path = tmp_path_factory.mktemp("motion") / "shaky.mp4"
    write_clip(path, n_frames=len(clip), frames=list(clip.frames()), vfr=True, width=320,
               height=240)
    return clip, path


def test_analyze_writes_the_motion_keyed_by_pts_and_render_reuses_it(shaky, tmp_path):
    clip, source = shaky
    pipeline = Pipeline.from_yaml(None)
    motion = pipeline.analyze(source, tmp_path / "motion.json")
    data = json.loads((tmp_path / "motion.json").read_text())
    assert data["format"] == "stabflow-motion" and data["version"] == 1
    assert data["stream"]["width"] == 320 and data["transform"] == "rigid"
    base = Fraction(data["stream"]["time_base"])
    assert [float(f["pts"] * base) for f in data["frames"]] == probe(source)["pts"]
    for index in range(1, len(clip)):
        px, deg = motion_error(motions.RigidTransform.from_vector(motion.motions[index]),
                               clip.motions[index])
        assert px < 0.3 and deg < 0.1, index
    rendered = pipeline.render(source, tmp_path / "motion.json", tmp_path / "out.mp4")
    assert rendered.analysis_fps == 0.0  # nothing was analysed
    ran = pipeline.run(source, tmp_path / "ran.mp4")
    np.testing.assert_allclose(rendered.path, ran.path, atol=1e-9)
    np.testing.assert_allclose(rendered.desired, ran.desired, atol=1e-9)
    assert probe(tmp_path / "out.mp4")["pts"] == probe(source)["pts"]
    # Another smoother and compensator on the same motion, through the CLI.
    result = CliRunner().invoke(main, ["render", str(source), str(tmp_path / "motion.json"),
                                       "-o", str(tmp_path / "g.mp4"), "--set", "smoother=gaussian",
                                       "-q"])
    assert result.exit_code == 0 and len(probe(tmp_path / "g.mp4")["pts"]) == len(clip)


def test_csv_export_has_a_row_per_frame_with_motion_and_pose(shaky, tmp_path):
    clip, source = shaky
    result = CliRunner().invoke(main, ["analyze", str(source), "-o", str(tmp_path / "m.csv"),
                                       "--export", "csv", "-q"])
    assert result.exit_code == 0
    lines = (tmp_path / "m.csv").read_text().splitlines()
    assert lines[0] == "frame,pts,seconds,status,matches,used,dx,dy,dtheta,x,y,theta"
    assert len(lines) == len(clip) + 1
    x = np.array([float(line.split(",")[9]) for line in lines[1:]])
    assert np.sqrt(np.mean((x - clip.poses[:, 0]) ** 2)) < 0.5


def test_a_motion_of_another_video_or_a_damaged_file_is_refused_naming_it(shaky, tmp_path):
    clip, source = shaky
    pipeline = Pipeline.from_yaml(None)
    motion = pipeline.analyze(source, tmp_path / "m.json")
    other = tmp_path / "other.mp4"
    write_clip(other, n_frames=len(clip), frames=list(clip.frames()), vfr=False, width=320,
               height=240, rate=30)
    with pytest.raises(MediaError, match="has pts .* it was measured on another video"):
        pipeline.render(other, motion, tmp_path / "o.mp4")
    small = tmp_path / "small.mp4"
    write_clip(small)
    with pytest.raises(MediaError, match="is 160x120, the motion was measured on 320x240"):
        pipeline.render(small, motion, tmp_path / "o.mp4")
    data = json.loads((tmp_path / "m.json").read_text())
    data["frames"][3]["motion"] = [1.0, "x", 0.0]
    (tmp_path / "bad.json").write_text(json.dumps(data))
    with pytest.raises(MediaError, match=r"bad.json: frames\[3\].motion: must be 3 finite"):
        motions.read(tmp_path / "bad.json")
    assert not list(tmp_path.glob("*.partial*")) and not (tmp_path / "o.mp4").exists()


@pytest.mark.skipif(shutil.which("ffmpeg") is None, reason="needs ffmpeg with vid.stab")
def test_vidstab_transforms_are_imported_as_the_same_motion(tmp_path):
    filters = subprocess.run(["ffmpeg", "-hide_banner", "-filters"], capture_output=True,
                             text=True).stdout
    if "vidstabdetect" not in filters:
        pytest.skip("this ffmpeg has no vid.stab")
    clip = make_clip(320, 240, 20, shake_px=2.0, shake_deg=0.0, pan_px_per_frame=(2.0, -1.0),
                     seed=3)
    source = tmp_path / "pan.mp4"
    write_clip(source, n_frames=len(clip), frames=list(clip.frames()), vfr=False, audio=None,
               width=320, height=240, rate=30)
    subprocess.run(["ffmpeg", "-v", "error", "-y", "-i", str(source), "-vf",
                    f"vidstabdetect=result={tmp_path / 'pan.trf'}", "-f", "null", "-"],
                   check=True)
    imported = motions.read(tmp_path / "pan.trf", (320, 240))
    assert len(imported) == len(clip) and imported.statuses[0] == "ok"
    errors = [motion_error(motions.RigidTransform.from_vector(imported.motions[t]),
                           clip.motions[t])[0] for t in range(1, len(clip))]
    assert np.median(errors) < 0.6  # vid.stab measures whole pixels
    summary = Pipeline.from_yaml(None).render(source, tmp_path / "pan.trf", tmp_path / "o.mp4")
    assert summary.frames == len(clip)
    np.testing.assert_allclose(summary.path, imported.path(), atol=1e-9)


def test_plot_draws_the_path_the_render_smooths(shaky, tmp_path):
    pytest.importorskip("matplotlib")
    from stabflow import plot as plots

    _, source = shaky
    pipeline = Pipeline.from_yaml(None)
    motion = pipeline.analyze(source, tmp_path / "m.json")
    rendered = pipeline.render(source, motion, tmp_path / "o.mp4")
    np.testing.assert_allclose(plots.smoothed(motion, pipeline), rendered.desired, atol=1e-9)
    result = CliRunner().invoke(main, ["plot", str(tmp_path / "m.json"), "-o",
                                       str(tmp_path / "path.png")])
    assert result.exit_code == 0
    assert (tmp_path / "path.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def pan(tmp_path_factory):
    """The 8-frame 160x120 clip panning by (2, -1) px a frame that pan.trf describes."""
    clip = make_clip(160, 120, 8, shake_px=0.0, shake_deg=0.0, pan_px_per_frame=(2.0, -1.0))
    path = tmp_path_factory.mktemp("pan") / "pan.mp4"
    write_clip(path, n_frames=len(clip), frames=list(clip.frames()), vfr=False, audio=None,
               rate=25)
    return path


def test_the_committed_vidstab_file_is_imported_and_rendered(pan, tmp_path):
    imported = motions.read(PAN_TRF, (160, 120))
    assert imported.statuses == ["ok"] * 6 + ["weak", "ok"]  # frame 7 has two fields
    pan_frames = [1, 2, 3, 5, 7]
    np.testing.assert_allclose(np.array(imported.motions)[pan_frames],
                               [[2.0, -1.0, 0.0]] * len(pan_frames), atol=1e-6)
    rolled = imported.motions[4]  # whole-pixel vectors: the roll's rounded at each field
    assert abs(rolled[0] - 2) < 0.1 and abs(rolled[1] + 1) < 0.1 and abs(rolled[2] - 0.02) < 2e-3
    assert imported.used[5] == imported.matches[5] - 1  # the moving object's field left out
    summary = Pipeline.from_yaml(None).render(pan, PAN_TRF, tmp_path / "o.mp4")
    assert summary.frames == 8 and len(probe(tmp_path / "o.mp4")["pts"]) == 8
    np.testing.assert_allclose(summary.path, imported.path(), atol=1e-9)


def test_plot_of_a_vidstab_file_takes_the_size_from_its_video(pan, tmp_path):
    pytest.importorskip("matplotlib")
    figure = tmp_path / "path.png"
    missing = CliRunner().invoke(main, ["plot", str(PAN_TRF), "-o", str(figure)])
    assert missing.exit_code == 2 and missing.output.splitlines() == [
        f"stabflow: error: {PAN_TRF}: a vid.stab file does not record the video's size: give "
        "the video it was measured on (--video IN)"]
    result = CliRunner().invoke(main, ["plot", str(PAN_TRF), "--video", str(pan), "-o",
                                       str(figure)])
    assert result.exit_code == 0, result.output
    assert figure.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    motion = tmp_path / "m.json"
    motions.read(PAN_TRF, (160, 120)).write(motion)
    needless = CliRunner().invoke(main, ["plot", str(motion), "--video", str(pan), "-o",
                                         str(figure)])
    assert needless.exit_code == 2 and "--video: only a vid.stab .trf needs it" in needless.output
