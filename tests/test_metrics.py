"""stabflow metrics: the neutral measures, against clips whose motion is known."""

import dataclasses
import json

from click.testing import CliRunner

from media import write_clip
from stabflow import metrics
from stabflow.cli import main
from stabflow.synthetic import make_clip


def test_a_smooth_output_of_a_shaky_input_scores_smooth_still_and_uncropped(tmp_path):
    """The shaky clip against its own clean rendering (the intended slow sway, no shake): what a
    perfect stabilizer would output."""
    shaky = make_clip(320, 240, 90, shake_px=3.0, shake_deg=0.5, sway_px=8.0,
                      sway_seconds=6.0, seed=5)
    clean = dataclasses.replace(shaky, poses=shaky.intended)
    source, output = tmp_path / "shaky.mp4", tmp_path / "clean.mp4"
    for path, clip in ((source, shaky), (output, clean)):
        write_clip(path, n_frames=len(clip), frames=list(clip.frames()), vfr=False, audio=None,
                   width=clip.width, height=clip.height, rate=30)
    figures = metrics.compare(source, output)
    assert figures.frames_in == figures.frames_out == 90
    assert figures.itf_out > figures.itf_in
    assert figures.jitter_in_px > 3.0 and figures.jitter_out_px < 0.5
    assert min(figures.stability_out) > 0.7 and max(figures.stability_in) < 0.5
    # Each output frame is its input frame moved by the shake only: nearly all of it is shown,
    # undistorted.
    assert figures.framing.fov_mean > 0.9 and figures.framing.distortion_min > 0.98

    result = CliRunner().invoke(main, ["metrics", str(source), str(output), "--json"])
    assert result.exit_code == 0
    assert json.loads(result.output)["jitter_out_px"] == figures.jitter_out_px


def test_a_missing_or_unreadable_file_is_one_line_naming_it(tmp_path, clip):
    bad = tmp_path / "bad.mp4"
    bad.write_bytes(b"nothing here" * 50)
    for args, named in (([clip, tmp_path / "none.mp4"], "none.mp4: no such file"),
                        ([clip, bad], "bad.mp4: not a video FFmpeg can read")):
        result = CliRunner().invoke(main, ["metrics", *map(str, args)])
        assert result.exit_code != 0 and named in result.output
        assert "Traceback" not in result.output


def test_jitter_is_the_shake_seen_at_the_centre_not_the_lever_of_a_pan(tmp_path):
    """A steady pan whose only shake is roll about the frame's centre: the centre moves
    steadily, so no translation jitter is seen; the accumulated path, whose roll turns about
    frame 0's centre (up to 200 px away here), would put roll × 200 px into x and y."""
    clip = make_clip(320, 240, 70, shake_px=0.0, shake_deg=1.0, pan_px_per_frame=(3.0, 0.0),
                     seed=2)
    video = tmp_path / "roll.mp4"
    write_clip(video, n_frames=len(clip), frames=list(clip.frames()), vfr=False, audio=None,
               width=clip.width, height=clip.height, rate=30)
    measured = metrics.measure_video(video)
    px, degrees = metrics.jitter(measured.centre_path, 30)
    lever_px, _ = metrics.jitter(measured.path, 30)
    assert px < 0.3 and 0.6 < degrees < 1.4 and lever_px > 4 * px


def test_clips_that_are_not_one_stabilized_from_the_other_are_refused_saying_why(tmp_path, clip):
    bigger, longer = tmp_path / "bigger.mp4", tmp_path / "longer.mp4"
    write_clip(bigger, width=320, height=240)
    write_clip(longer, n_frames=30)
    for output, why in ((bigger, "320x240 pictures, not 160x120 (or 320x120 side by side)"),
                        (longer, "30 frames, not 24")):
        result = CliRunner().invoke(main, ["metrics", str(clip), str(output)])
        assert result.exit_code == 2
        assert result.output.splitlines() == [
            f"stabflow: error: {output}: not a stabilized version of {clip}: {why}"]


def test_a_side_by_side_or_padded_output_is_measured_on_its_stabilized_picture(
        tmp_path, write_pipeline):
    """``run --side-by-side`` writes the input on the left; an odd size is padded to an even
    one for yuv420p: both are the same frames, measured where the stabilized picture is."""
    odd = tmp_path / "odd.mp4"
    write_clip(odd, width=161, height=121, pix_fmt="yuv444p")
    for extra, note in ((["--side-by-side"], " (side by side: the right half measured)"),
                        (["--set", "sink.pix_fmt=yuv420p"], "")):  # padded to 162x122
        output = tmp_path / "out.mp4"
        ran = CliRunner().invoke(main, ["run", str(write_pipeline()), "-i", str(odd), "-o",
                                        str(output), "-q", "--overwrite", *extra])
        assert ran.exit_code == 0, ran.output
        result = CliRunner().invoke(main, ["metrics", str(odd), str(output)])
        assert result.exit_code == 0, result.output
        lines = result.output.splitlines()
        assert lines[0] == "frames      24 -> 24" + note
        # Each output frame tracked back into its input frame: most of the picture is kept.
        cropping = next(line for line in lines if line.startswith("cropping"))
        assert float(cropping.split()[1]) > 0.7
