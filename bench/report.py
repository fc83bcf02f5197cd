"""Rows, the Markdown table, the legend, the PASS/FAIL verdicts and the whole report of the
benchmark: :func:`document` is what ``bench/run.py`` prints and, after a full run, writes to
``docs/benchmarks.md``."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from bench.clips import FIXED_CAMERA
from bench.fill import BAND, CENTRE, GROW, MIN_UNCOVERED, WORSE_DB
from bench.metrics import MARGIN

TRANSCODE = "input / plain x264"
MAX_ERROR_PX = 0.5
MAX_RATIO_1080P = 1.4
MAX_MEMORY_GROWTH = 1.10
MAX_TRACKED_BORDER = 0.005
# Issue 9's speed and memory targets: × the plain transcode, by preset and frame size.
MAX_RATIO = {("stabflow fast", "480x360"): 1.2, ("stabflow fast", "1080p"): 1.2,
             ("stabflow default", "480x360"): 2.0, ("stabflow default", "1080p"): 1.25}
MIN_FAST_ANALYSIS_FPS = 300  # the fast preset's analysis alone at 640x360
MAX_FAST_LOSS = 0.15  # fast's jitter and path error at most this much above the default's
MIN_FAST_FOV = 0.9  # issue 24: the share of the picture fast keeps (mean field of view)
MAX_EXTRA_MIB = {"1080p": 150, "4K": 400}  # peak memory above the transcode's


@dataclass
class Row:
    """One tool on one clip. ``None`` means not applicable or not measurable."""

    clip: str
    tool: str
    frames: int
    size: str
    itf_in: float | None = None
    itf_out: float | None = None
    itf_crop_in: float | None = None
    itf_crop_out: float | None = None
    jitter_in_px: float | None = None
    jitter_out_px: float | None = None
    jitter_out_deg: float | None = None
    gt_path_px: float | None = None
    gt_path_deg: float | None = None
    gt_step_px: float | None = None
    residual_px: float | None = None
    residual_deg: float | None = None
    analysis_fps: float | None = None
    analysis_alone_fps: float | None = None  # bench/analysis_speed.py's: no decode, no encode
    e2e_fps: float | None = None
    e2e_seconds: float | None = None
    vs_transcode: float | None = None
    peak_mib: float | None = None
    border_own_max: float | None = None  # the compensator's own geometry, worst frame
    border_mean: float | None = None  # neutral tracker: share of output pixels not this frame
    border_max: float | None = None
    fov_mean: float | None = None  # neutral tracker: share of the input frame shown
    fov_min: float | None = None
    background_px: float | None = None  # generated clips: shake left on the scene
    filled_mean: float | None = None  # stabflow: share of output pixels filled from
    filled_max: float | None = None  # neighbouring frames (RunSummary.filled), mean / worst
    band_db: float | None = None  # generated clips: mean PSNR of the border band against the
    centre_db: float | None = None  # clean scene, and of the centre (bench/fill.py)
    band_gap_db: float | None = None  # mean of band − centre per frame (negative: band worse)
    band_worse: float | None = None  # share of frames whose band is > WORSE_DB below the centre
    band_lost: int = 0  # frames the fill measure could not register to the clean scene
    uncovered_db: float | None = None  # PSNR of the pixels not showing the current input frame
    followed_subject: bool = False  # a followed-subject clip: the background target applies
    identical_pairs: int = 0
    lost_pairs: int = 0
    commands: list[str] = field(default_factory=list)

    @property
    def itf_gain(self) -> float | None:
        return _minus(self.itf_out, self.itf_in)

    @property
    def itf_crop_gain(self) -> float | None:
        return _minus(self.itf_crop_out, self.itf_crop_in)


def _minus(a, b):
    return None if a is None or b is None else a - b


def _f(value, digits=2, signed=False) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "—"
    return f"{value:+.{digits}f}" if signed else f"{value:.{digits}f}"


def _pair(a, b, digits=2) -> str:
    return "—" if a is None else f"{_f(a, digits)} / {_f(b, digits)}"


COLUMNS = ("clip", "tool", "frames", "ITF in → out dB", "ITF gain dB", "gain crop dB",
           "jitter in → out px", "border own max / tracked mean / max %", "FOV mean / min",
           "GT path px / °", "GT step px", "out resid px / °", "background px",
           "analysis fps", "e2e fps", "× transcode", "peak MiB")


def _border(row: Row) -> str:
    if row.border_mean is None:
        return "—"
    percent = lambda value: _f(None if value is None else 100 * value, 1)  # noqa: E731
    return (f"{percent(row.border_own_max)} / {percent(row.border_mean)} / "
            f"{percent(row.border_max)}")


def _percents(a, b) -> str:
    return "—" if a is None else f"{_f(100 * a, 1)} / {_f(None if b is None else 100 * b, 1)}"


def _gap(row: Row) -> str:
    if row.band_gap_db is None:
        return "—"
    lost = f" ({row.band_lost} frames unregistered)" if row.band_lost else ""
    return f"{_f(row.band_gap_db, signed=True)} / {_f(100 * row.band_worse, 0)} %{lost}"


def table(rows: list[Row]) -> str:
    """The per-clip Markdown table."""
    lines = ["| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    for row in rows:
        is_transcode = row.tool == TRANSCODE
        itf = _f(row.itf_in) if is_transcode else f"{_f(row.itf_in)} → {_f(row.itf_out)}"
        jitter = _f(row.jitter_in_px) if is_transcode else \
            f"{_f(row.jitter_in_px)} → {_f(row.jitter_out_px)}"
        cells = [row.clip, row.tool, str(row.frames), itf, _f(row.itf_gain, signed=True),
                 _f(row.itf_crop_gain, signed=True), jitter, _border(row),
                 _pair(row.fov_mean, row.fov_min), _pair(row.gt_path_px, row.gt_path_deg),
                 _f(row.gt_step_px),
                 _pair(row.residual_px, row.residual_deg), _f(row.background_px),
                 _f(row.analysis_fps, 1),
                 _f(row.e2e_fps, 1), _f(row.vs_transcode), _f(row.peak_mib, 0)]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


FILL_COLUMNS = ("clip", "tool", "FOV mean / min", "border own max / tracked mean / max %",
                "filled mean / max %", "band / centre dB", "band gap dB / frames > 6 dB",
                "not-this-frame pixels dB")


def fill_table(rows: list[Row]) -> str:
    """The fill of the output's border (issue 20): the generated clips' rows, the picture kept
    and the border beside stabflow's filled share and the band PSNR against the clean scene;
    empty when no row has a band figure."""
    rows = [row for row in rows if row.band_db is not None]
    if not rows:
        return ""
    lines = ["| " + " | ".join(FILL_COLUMNS) + " |", "|" + "---|" * len(FILL_COLUMNS)]
    for row in rows:
        cells = [row.clip, row.tool, _pair(row.fov_mean, row.fov_min), _border(row),
                 _percents(row.filled_mean, row.filled_max),
                 _pair(row.band_db, row.centre_db, 1), _gap(row), _f(row.uncovered_db, 1)]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


LEGEND = f"""\
Legend (all figures from the same run; every output measured by the same neutral method):
- ITF: mean PSNR (dB) of consecutive luma frames, whole frame (the paper's Table I metric);
  bit-identical consecutive pairs (duplicated frames, PSNR infinite) are skipped. "gain" =
  ITF(output) − ITF(input). "gain crop": the same on the centre crop with {MARGIN:.0%} cut off
  every side (discounts black borders and zoom).
- Neutral motion estimator (not stabflow's): OpenCV goodFeaturesToTrack, per cell of a 4x4
  grid (centre crop, away from black fill) + pyramidal Lucas-Kanade with a forward-backward check + RANSAC similarity
  (estimateAffinePartial2D), frames > 960 px wide tracked downscaled. Each frame pair's shift
  of the frame's centre and its roll, summed over the frames, is the picture's motion as seen
  (x, y, θ); jitter = RMS over frames of |that − its 1 s centred moving average| (px). (Summed
  shifts, not the accumulated similarities: there a roll or a zoom about the current centre
  also moves the offset from frame 0's, which nobody sees as shake.)
- border: share of output pixels that do not show the current input frame (black, replicated,
  kept from earlier frames or blurred), worst frame by the compensator's own geometry
  (stabflow's RunSummary.border), then mean and worst frame by the neutral tracker, which maps
  each output frame back into its input frame (corners of the output's centre tracked by
  pyramidal Lucas-Kanade, RANSAC similarity). FOV: share of the input frame the output shows,
  from the same mapping, mean and worst frame.
- filled: stabflow's own count (RunSummary.filled) of the output pixels filled from
  neighbouring frames, mean and worst frame, % ("—": no such fill, or a stabflow without the
  figure).
- GT path: the tool's own camera-path estimate against the true accumulated poses of a
  generated clip, RMS px over both axes / RMS degrees (stabflow: RunSummary.path; vid.stab: its
  global_motions.trf, debug=1, accumulated). GT step: RMS px error of the frame-to-frame
  motions (no accumulation, so no drift). On the "{TRANSCODE}" row these columns give the
  neutral estimator on the input against the truth: the measurement's own noise floor.
- background: generated clips: each output frame registered (corners outside the subject's
  and the moving objects' boxes, Lucas-Kanade, RANSAC similarity) to the clean rendering of the
  scene at the intended motion, and the jitter of that registration, px: the shake left on the
  scene, whatever the intended motion (a sway's own turns count in jitter, not here). Its
  target (≤ 0.5 px) is the followed-subject clips'.
- band / centre, band gap (issue 20, full-frame stabilization; generated clips): each output
  frame registered with a similarity to the clean rendering of the scene at the intended
  camera pose at the same time (corners of the clean frame's central {CENTRE:.0%}, away from the
  objects, tracked into the output by Lucas-Kanade, RANSAC fit, then Gauss-Newton on the
  pixels: a few hundredths of a pixel), then PSNR (luma, dB) against the clean scene seen
  through that registration, of the outer band ({BAND:.0%} of the short side all around the
  frame) and of the centre (the central {CENTRE:.0%} of each dimension), both leaving out every
  moving object and the followed subject at the frame's own time (whole boxes, grown by
  {GROW:.0%} of the short side; an object a fill brings from another time counts as an error).
  Means over the frames (`--quick`: every second frame); gap: mean of band − centre per frame
  (negative: the border shows the scene worse than the centre does; on the "{TRANSCODE}" row,
  the input itself: the measure's floor, within about ±0.6 dB), then the share of frames
  whose band is more than {WORSE_DB:g} dB below their centre. not-this-frame pixels: PSNR of
  the output pixels whose place in the input frame (from the same registration and the
  clip's true poses) lies outside it, i.e. what a fill made, mean over the frames with at
  least {MIN_UNCOVERED:.1%} of them. `bench/run.py --sheets DIR` draws
  the worst frames; `bench/fill_sheet.py` measures any pipeline and settings the same way.
- out resid: the stabilized output's motion as seen (as for jitter) minus the best fit of the
  intended motion (a constant for a still camera, a straight line for a linear pan), RMS px / °:
  0 is a perfectly still output or perfectly uniform pan.
- analysis fps: stabflow's in-process motion analysis (RunSummary.analysis_fps); vid.stab's
  vidstabdetect pass, wall clock including its decode. e2e fps: frames / wall seconds of the
  whole child process(es) (vid.stab: detect + transform), median over --repeat.
- × transcode: end-to-end wall time / ffmpeg's plain transcode of the same clip with the same
  encoder settings (libx264 preset medium crf 18 yuv420p, audio copied), measured in this run.
  The plain transcode is the baseline for every tool. Paired: each of the --repeat rounds runs
  the transcode and every tool back to back, and the figure is the median of the rounds'
  ratios.
- peak MiB: max resident set size of the tool's own process(es), from rusage of a child forked
  by a small launcher (bench/peak_rss.py, floor ≈ 7 MiB); vid.stab: the larger of its two
  ffmpeg processes; max over --repeat.
"""


FILL_ABOUT = """\
How well each output's border shows the scene, on the generated clips (whose clean scene is
known): the band against the centre, and stabflow's share of pixels filled from neighbouring
frames beside the picture kept (columns in the legend)."""


def verdicts(rows: list[Row]) -> list[dict]:
    """One verdict per target of the issue, with the numbers it rests on."""
    by = {(row.clip, row.tool): row for row in rows}
    clips = list(dict.fromkeys(row.clip for row in rows))
    return [_itf_fixed_camera(by, clips), _itf_paper(by, clips),
            _gt_error_bound(by, clips, rows),
            _gt_error_vs_vidstab(by, clips, rows), _speed_1080p(by, rows), _memory_flat(by),
            _border_free(by, clips),
            _framing_against(by, clips, "stabflow default", "vid.stab"),
            _framing_against(by, clips, "stabflow smooth", "vid.stab smoothing=30"),
            _framing_against(by, clips, "stabflow tripod", "vid.stab tripod=1", strict=True),
            _followed_subject(by, clips), _speed_targets(by, rows), _fast_analysis(rows),
            _fast_quality(by, clips), _memory_targets(by, rows)]


def _size_class(size: str) -> str | None:
    """The size classes the speed and memory targets name: 480x360, 1080p, 4K."""
    width, height = (int(v) for v in size.split("x"))
    return {360: "480x360" if width == 480 else None, 1080: "1080p", 2160: "4K"}.get(height)


def _speed_targets(by, rows) -> dict:
    checks = []
    for row in rows:
        limit = MAX_RATIO.get((row.tool, _size_class(row.size)))
        if limit is None or row.vs_transcode is None:
            continue
        vs = by.get((row.clip, "vid.stab"))
        checks.append((row.vs_transcode <= limit,
                       f"{row.clip} ({row.size}): {row.tool} {row.vs_transcode:.2f}× the "
                       f"transcode (limit {limit}; vid.stab "
                       f"{_f(vs.vs_transcode if vs else None)}×)"))
    return _verdict("end-to-end time against the transcode: fast ≤ 1.2× at 480x360 and "
                    "1080p; default ≤ 2.0× at 480x360 and ≤ 1.25× at 1080p", checks)


def _fast_analysis(rows) -> dict:
    checks = [(row.analysis_alone_fps >= MIN_FAST_ANALYSIS_FPS,
               f"{row.clip}: {row.analysis_alone_fps:.0f} fps (limit {MIN_FAST_ANALYSIS_FPS})")
              for row in rows if row.tool == "stabflow fast" and row.size == "640x360"
              and row.analysis_alone_fps]
    return _verdict(f"fast preset: analysis alone ≥ {MIN_FAST_ANALYSIS_FPS} fps at 640x360",
                    checks)


def _fast_quality(by, clips) -> dict:
    """fast's jitter, and its path error where the truth is known, within MAX_FAST_LOSS of the
    default's, and at least MIN_FAST_FOV of the picture kept, on every clip."""
    checks = []
    for clip in clips:
        fast, default = by.get((clip, "stabflow fast")), by.get((clip, "stabflow default"))
        if fast is None or default is None or None in (fast.jitter_out_px,
                                                        default.jitter_out_px):
            continue
        bound = 1 + MAX_FAST_LOSS
        ok = fast.jitter_out_px <= bound * default.jitter_out_px
        text = f"{clip}: jitter {fast.jitter_out_px:.2f} vs {default.jitter_out_px:.2f} px"
        if fast.gt_path_px is not None and default.gt_path_px is not None:
            ok &= fast.gt_path_px <= bound * default.gt_path_px
            text += f", path error {fast.gt_path_px:.3f} vs {default.gt_path_px:.3f} px"
        if fast.fov_mean is not None:
            ok &= fast.fov_mean >= MIN_FAST_FOV
            text += f", field of view {fast.fov_mean:.3f}"
        checks.append((ok, text))
    return _verdict(f"fast preset: jitter and path error within {MAX_FAST_LOSS:.0%} of the "
                    f"default's, at least {MIN_FAST_FOV:g} of the picture kept, on every clip",
                    checks)


def _memory_targets(by, rows) -> dict:
    checks = []
    for row in rows:
        size = _size_class(row.size)
        if size not in MAX_EXTRA_MIB or not row.tool.startswith("stabflow ") or \
                row.peak_mib is None:
            continue
        plain = by.get((row.clip, TRANSCODE))
        if plain is None or plain.peak_mib is None:
            continue
        extra = row.peak_mib - plain.peak_mib
        checks.append((extra <= MAX_EXTRA_MIB[size],
                       f"{row.clip} ({row.size}): {row.tool} {row.peak_mib:.0f} MiB, transcode "
                       f"{plain.peak_mib:.0f} MiB: +{extra:.0f} (limit +{MAX_EXTRA_MIB[size]})"))
    return _verdict("peak memory ≤ the transcode's + 150 MiB at 1080p and + 400 MiB at 4K",
                    checks)


MAX_BACKGROUND_PX = 0.5


def _followed_subject(by, clips) -> dict:
    checks = []
    for clip in clips:
        row, vs = by.get((clip, "stabflow default")), by.get((clip, "vid.stab"))
        if row is None or row.background_px is None or not row.followed_subject:
            continue
        source = by.get((clip, TRANSCODE))
        checks.append((row.background_px <= MAX_BACKGROUND_PX,
                       f"{clip}: {row.background_px:.2f} px left on the scene of "
                       f"{_f(source.background_px if source else None)} (vid.stab "
                       f"{_f(vs.background_px if vs else None)}; limit {MAX_BACKGROUND_PX})"))
    return _verdict("default pipeline: background residual ≤ 0.5 px on every followed-subject "
                    "clip", checks)


def _verdict(target: str, checks: list[tuple[bool, str]]) -> dict:
    if not checks:
        return {"target": target, "status": "N/A", "details": ["no clip to check"]}
    status = "PASS" if all(ok for ok, _ in checks) else "FAIL"
    return {"target": target, "status": status,
            "details": [("ok   " if ok else "FAIL ") + text for ok, text in checks]}


def _itf_fixed_camera(by, clips) -> dict:
    checks = []
    for clip in FIXED_CAMERA:
        tripod, vs = by.get((clip, "stabflow tripod")), by.get((clip, "vid.stab"))
        if tripod and vs and tripod.itf_gain is not None and vs.itf_gain is not None:
            checks.append((tripod.itf_gain >= vs.itf_gain,
                           f"{clip}: tripod {tripod.itf_gain:+.2f} dB vs vid.stab "
                           f"{vs.itf_gain:+.2f} dB (crop: {_f(tripod.itf_crop_gain, signed=True)}"
                           f" vs {_f(vs.itf_crop_gain, signed=True)})"))
    return _verdict("ITF gain ≥ vid.stab's on the fixed-camera clips (tripod pipeline)", checks)


def _itf_paper(by, clips) -> dict:
    """The paper as printed (``paper``) on the fixed-camera clips: its ITF gain, against the
    +5 to +7 dB the paper's text reports (its Table I lost its values in our copy)."""
    checks = []
    for clip in FIXED_CAMERA:
        paper = by.get((clip, "stabflow paper"))
        if paper and paper.itf_gain is not None:
            checks.append((paper.itf_gain >= 5.0,
                           f"{clip}: paper {paper.itf_in:.2f} → {paper.itf_out:.2f} dB "
                           f"({paper.itf_gain:+.2f} dB; crop "
                           f"{_f(paper.itf_crop_gain, signed=True)})"))
    target = ("the paper as printed on the fixed-camera clips: ITF gain beside the paper's "
              "+5 to +7 dB (its Table I values did not survive in our copy)")
    if not checks:
        return _verdict(target, checks)
    return {"target": target, "status": "REPORTED",
            "details": [("at or above " if ok else "below ") + "+5 dB: " + text
                        for ok, text in checks]}


def _ground_truth_clips(clips, rows):
    return [c for c in clips if any(r.clip == c and r.gt_path_px is not None
                                    and r.tool == "stabflow default" for r in rows)]


def _gt_error_bound(by, clips, rows) -> dict:
    checks = []
    for clip in _ground_truth_clips(clips, rows):
        row = by[(clip, "stabflow default")]
        if row.size != "640x360":
            continue
        checks.append((row.gt_path_px <= MAX_ERROR_PX,
                       f"{clip}: {row.gt_path_px:.3f} px RMS ({row.gt_path_deg:.3f}°) "
                       f"(limit {MAX_ERROR_PX})"))
    return _verdict(f"default pipeline's ground-truth path error ≤ {MAX_ERROR_PX} px RMS at "
                    f"640x360", checks)


def _gt_error_vs_vidstab(by, clips, rows) -> dict:
    checks = []
    for clip in _ground_truth_clips(clips, rows):
        row, vs = by[(clip, "stabflow default")], by.get((clip, "vid.stab"))
        if vs is None or vs.gt_path_px is None:
            continue
        checks.append((row.gt_path_px < vs.gt_path_px,
                       f"{clip}: {row.gt_path_px:.3f} px vs vid.stab {vs.gt_path_px:.3f} px "
                       f"(output residual {_f(row.residual_px)} vs {_f(vs.residual_px)} px)"))
    return _verdict("default pipeline's ground-truth error below vid.stab's on every "
                    "generated clip", checks)


def _border_free(by, clips) -> dict:
    """The default pipeline shows no border in any frame: none by its own geometry, at most
    MAX_TRACKED_BORDER by the neutral tracker (whose fit has its own error)."""
    checks = []
    for clip in clips:
        row = by.get((clip, "stabflow default"))
        if row is None or row.border_max is None:
            continue
        own = row.border_own_max if row.border_own_max is not None else float("nan")
        checks.append((own <= 1e-6 and row.border_max <= MAX_TRACKED_BORDER,
                       f"{clip}: own geometry {100 * own:.2f} %, tracked worst frame "
                       f"{100 * row.border_max:.2f} % (limits 0 and "
                       f"{100 * MAX_TRACKED_BORDER:.1f} %)"))
    return _verdict("default pipeline: no border in any frame", checks)


def _framing_against(by, clips, ours: str, theirs: str, strict: bool = False) -> dict:
    """At least as much of the picture, and at most as much jitter (less, when ``strict``)."""
    checks = []
    for clip in clips:
        row, other = by.get((clip, ours)), by.get((clip, theirs))
        if row is None or other is None or None in (row.fov_mean, other.fov_mean,
                                                      row.jitter_out_px, other.jitter_out_px):
            continue
        stiller = row.jitter_out_px < other.jitter_out_px if strict else \
            row.jitter_out_px <= other.jitter_out_px
        checks.append((stiller and row.fov_mean >= other.fov_mean,
                       f"{clip}: jitter {row.jitter_out_px:.2f} vs {other.jitter_out_px:.2f} px, "
                       f"field of view {row.fov_mean:.3f} vs {other.fov_mean:.3f}"))
    relation = "less" if strict else "no more"
    return _verdict(f"{ours}: {relation} jitter than {theirs} at no smaller field of view",
                    checks)


def _speed_1080p(by, rows) -> dict:
    checks = []
    for row in rows:
        if row.tool != "stabflow default" or row.vs_transcode is None:
            continue
        if int(row.size.split("x")[1]) < 1080:
            continue
        others = ", ".join(f"{tool} {by[(row.clip, tool)].vs_transcode:.2f}×"
                           for tool in ("stabflow tripod", "vid.stab")
                           if (row.clip, tool) in by and by[(row.clip, tool)].vs_transcode)
        checks.append((row.vs_transcode <= MAX_RATIO_1080P,
                       f"{row.clip}: {row.vs_transcode:.2f}× plain transcode "
                       f"(limit {MAX_RATIO_1080P}; {others})"))
    return _verdict(f"end-to-end ≤ {MAX_RATIO_1080P}× the plain transcode at 1080p "
                    "(default pipeline)", checks)


def _memory_flat(by) -> dict:
    short, long = by.get(("gen_static_objects", "stabflow default")), \
        by.get(("gen_static_objects_long", "stabflow default"))
    if not short or not long:
        return _verdict("memory flat with length", [])
    ratio = long.peak_mib / short.peak_mib
    vs_short, vs_long = by.get(("gen_static_objects", "vid.stab")), \
        by.get(("gen_static_objects_long", "vid.stab"))
    vs_text = f"; vid.stab {vs_long.peak_mib / vs_short.peak_mib:.2f}×" \
        if vs_short and vs_long else ""
    return _verdict(f"memory flat with length (peak RSS growth ≤ {MAX_MEMORY_GROWTH}×)", [
        (ratio <= MAX_MEMORY_GROWTH,
         f"stabflow default: {short.frames} frames {short.peak_mib:.0f} MiB, {long.frames} "
         f"frames {long.peak_mib:.0f} MiB: {ratio:.2f}× (limit {MAX_MEMORY_GROWTH}){vs_text}")])


def verdict_text(items: list[dict]) -> str:
    lines = []
    for item in items:
        lines.append(f"- **{item['status']}** {item['target']}")
        lines.extend(f"    - {detail}" for detail in item["details"])
    return "\n".join(lines)


ABOUT = """\
stabflow's `default`, `fast`, `smooth`, `full` (full-frame) and, on fixed-camera clips, `tripod`
and `paper` (the paper as printed) pipelines against ffmpeg's vid.stab (vidstabdetect +
vidstabtransform: defaults, `smoothing=30`, and `tripod=1` on fixed-camera clips), on real clips and on generated clips with known shake, all encoded with
the same settings (libx264, preset medium, crf 18). Written by `make bench` (`bench/run.py`) at
the end of a full run; edits by hand are lost at the next one. The legend under the tables
defines every column."""

OTHER_BENCHMARKS = """\
Beside `bench/run.py`, each printing its own figures: `bench/analysis_speed.py CLIP default
fast` (the analysis alone, through `Analysis.step`), `bench/startup.py` (time to the first
decoded frame), `bench/memory.py` (peak memory at 1080p and 4K, and with length),
`bench/soak.py` (memory over 100,000 frames), `bench/batch.py` (files per minute with one and
two jobs and on a dask LocalCluster), `bench/followed_subject.py` (on how many of 90 generated
followed-subject clips the camera path is measured against the scene), `bench/tune_kalman.py`
(the kalman smoother's strength on synthetic paths), `bench/fov_bound.py` (the most of the
picture a border-free stabilizer can keep while removing all of a generated clip's shake) and
`bench/fill_sheet.py` (the fill measure and contact sheets for any pipeline and settings)."""


def machine_text(env: dict) -> str:
    """The machine and software the figures come from, from what ``env`` knows (no revision:
    the figures describe a run, and the date says when)."""
    parts = [f"{env['cpus']} CPUs" if env.get("cpus") else None, env.get("cpu"),
             env.get("machine"), env.get("system"),
             f"Python {env['python']}" if env.get("python") else None, env.get("ffmpeg"),
             f"stabflow {env['stabflow']}" if env.get("stabflow") else None]
    return ", ".join(part for part in parts if part) or "not recorded"


def document(rows: list[Row], verdict_items: list[dict], *, command: str, seconds: float,
             env: dict, date: str) -> str:
    """The whole report in Markdown: what was compared, the run (command, date, machine), the
    table, the verdict per target, the legend and the commands each tool ran."""
    commands, shown = [], set()
    for row in rows:
        if row.tool not in shown:
            shown.add(row.tool)
            commands.extend(f"- {row.tool}: `{line}`" for line in row.commands)
    parts = ["# Benchmarks", ABOUT,
             f"Command: `{command}`  \nDate: {date}; wall time of the run: "
             f"{seconds / 60:.1f} min  \nMachine: {machine_text(env)}",
             table(rows)]
    fills = fill_table(rows)
    if fills:
        parts += ["## Fill of the border", FILL_ABOUT, fills]
    parts += ["## Targets", verdict_text(verdict_items), LEGEND.rstrip()]
    if commands:
        parts += ["Commands, as run on the first clip (the same on every clip):",
                  "\n".join(commands)]
    parts += ["## Other benchmarks", OTHER_BENCHMARKS]
    return "\n\n".join(parts) + "\n"
