"""The clips the benchmark runs on: real footage from ``../shared/clips`` and generated clips.

Generated clips carry their ground truth (true accumulated camera poses and whether the intended
motion is still or a linear pan) so camera-path estimates and stabilized outputs can be scored
against it. They are encoded nearly losslessly (x264 crf 12) so the codec barely touches the truth.
"""

from __future__ import annotations

import dataclasses
import hashlib
import shutil
import subprocess
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from stabflow import synthetic
from stabflow.synthetic import SyntheticClip, make_clip

#: Real clips whose camera is meant to be still: the tripod pipeline's case.
FIXED_CAMERA = ("sculpture_hold", "dog_lawn_1080p", "desk_roll_cif")
VIDEO_SUFFIXES = (".mp4", ".avi", ".mkv", ".mov", ".webm")


@dataclass
class BenchClip:
    """One input video and what is known about it."""

    name: str
    path: Path
    fps: float
    width: int
    height: int
    frames: int
    fixed_camera: bool = False  # the camera is meant to be still (tripod pipeline applies)
    generated: bool = False
    true_poses: np.ndarray | None = field(default=None, repr=False)  # (N, 3), generated only
    intended: str | None = None  # "still", "pan" or "sway": the ideal output motion (generated)
    role: str = ""  # what the clip is for in the report
    clean: SyntheticClip | None = field(default=None, repr=False)  # the scene at the intended
    # motion, without shake, subject or objects (generated clips: background residual)
    object_boxes: list | None = field(default=None, repr=False)  # per frame, (x0, y0, x1, y1)
    # of each moving object or subject in view
    truth: "SyntheticClip | Spliced | None" = field(default=None, repr=False)  # generated: the
    # generator's clip itself (true poses, intended poses, background, objects), for the fill
    # measure (bench/fill.py)


def real_clips(folder: Path) -> list[BenchClip]:
    """Every video in ``folder`` (sorted by name), probed with ffprobe; none if it is absent."""
    if not folder.is_dir():
        return []
    clips = []
    for path in sorted(folder.iterdir()):
        if path.suffix.lower() not in VIDEO_SUFFIXES:
            continue
        fps, width, height, frames = probe(path)
        clips.append(BenchClip(path.stem, path, fps, width, height, frames,
                               fixed_camera=path.stem in FIXED_CAMERA, role="real"))
    return clips


def probe(path: Path) -> tuple[float, int, int, int]:
    """Frame rate, size and decoded frame count of the first video stream."""
    out = subprocess.run(
        ["ffprobe", "-v", "error", "-select_streams", "v:0", "-count_packets", "-show_entries",
         "stream=avg_frame_rate,r_frame_rate,width,height,nb_read_packets", "-of",
         "default=noprint_wrappers=1", str(path)],
        check=True, capture_output=True, text=True).stdout
    info = dict(line.split("=", 1) for line in out.split())
    rate = info.get("avg_frame_rate", "0/1")
    if rate in ("0/0", "0/1"):
        rate = info["r_frame_rate"]
    num, den = (float(v) for v in rate.split("/"))
    return num / den, int(info["width"]), int(info["height"]), int(info["nb_read_packets"])


@dataclass(frozen=True)
class GeneratedSpec:
    """How to make one generated clip (arguments of :func:`stabflow.synthetic.make_clip`)."""

    name: str
    intended: str  # "still", "pan" or "sway"
    width: int = 640
    height: int = 360
    frames: int = 150
    shake_px: float = 4.0
    shake_deg: float = 1.0
    pan: tuple[float, float] = (0.0, 0.0)
    sway_px: float = 0.0
    objects: int = 2
    seed: int = 0
    role: str = "ground truth"
    subject_area: float = 0.0  # a followed subject of this share of the frame (0: none)
    subject_busy: bool = True
    background_contrast: float = 1.0
    cross_border: bool = False  # the moving objects enter and leave across the frame's border
    then: "GeneratedSpec | None" = None  # a clip spliced after this one: a scene cut

    @property
    def total_frames(self) -> int:
        return self.frames + (self.then.total_frames if self.then is not None else 0)


FOLLOWED = "followed subject"  # the role of the clips the background target applies to


def generated_specs(quick: bool, need_1080p: bool) -> list[GeneratedSpec]:
    """Static, panning and swaying clips with moving objects at 640x360, one whose objects cross
    the frame's border, one with a scene cut (two clips spliced), a longer copy of the static
    one for the memory-versus-length check, the followed-subject clips, and a 1080p clip for
    speed if no real one exists."""
    short, long = (60, 240) if quick else (150, 600)
    specs = [
        GeneratedSpec("gen_static_objects", "still", frames=short, seed=1),
        GeneratedSpec("gen_pan_objects", "pan", frames=short, pan=(3.0, 1.0), seed=2),
        GeneratedSpec("gen_sway_objects", "sway", frames=short, sway_px=60.0, seed=4,
                      role="large slow intended sway"),
        GeneratedSpec("gen_static_objects_long", "still", frames=long, seed=1,
                      role="memory vs length"),
        GeneratedSpec("gen_cross_objects", "still", frames=short, objects=3, cross_border=True,
                      seed=10, role="objects crossing the border"),
        GeneratedSpec("gen_cut", "pan", frames=short // 2, pan=(2.0, 0.5), seed=11, role=CUT,
                      then=GeneratedSpec("gen_cut_b", "still", frames=short - short // 2,
                                         seed=12)),
    ]
    follow = dict(frames=short, objects=0, role=FOLLOWED)
    specs += [
        GeneratedSpec("gen_follow_busy", "still", subject_area=0.1, seed=5, **follow),
        GeneratedSpec("gen_follow_weak", "still", subject_area=0.1, background_contrast=1 / 3,
                      seed=6, **follow),
        GeneratedSpec("gen_follow_pan_weak", "pan", pan=(2.0, 0.5), subject_area=0.05,
                      subject_busy=False, background_contrast=1 / 3, seed=7, **follow),
        GeneratedSpec("gen_follow_large_sway", "sway", sway_px=40.0, subject_area=0.25,
                      subject_busy=False, seed=8, **follow),
    ]
    if need_1080p:
        specs.append(GeneratedSpec("gen_static_1080p", "still", 1920, 1080,
                                   frames=60 if quick else 120, shake_px=12.0, seed=3,
                                   role="1080p speed"))
    if not quick:
        specs.append(GeneratedSpec("gen_static_4k", "still", 3840, 2160, frames=60,
                                   shake_px=24.0, seed=9, role=UHD))
    return specs


UHD = "4K speed and memory"  # the role of the 3840x2160 clip: only the speed presets run on it
CUT = "scene cut"  # two generated clips spliced: no accumulated truth across the cut


def stabflow_pipelines(clip: BenchClip) -> list[str]:
    """The presets the bench runs on ``clip``: the default, fast, smooth and full-frame ones
    everywhere (default, fast and full-frame only at 4K, where every encode is slow), tripod
    and the paper as printed on real fixed-camera clips."""
    if clip.role == UHD:
        return ["default", "fast", "full"]
    return ["default", "fast", "smooth", "full"] + (["tripod", "paper"] if _fixed_real(clip)
                                                     else [])


def vidstab_variants(clip: BenchClip) -> list[str]:
    """The vid.stab variants compared on ``clip`` (:data:`bench.tools.VIDSTAB_VARIANTS`)."""
    if clip.role == UHD:
        return ["vid.stab"]
    return ["vid.stab", "vid.stab smoothing=30"] + (["vid.stab tripod=1"] if _fixed_real(clip)
                                                    else [])


def _fixed_real(clip: BenchClip) -> bool:
    return clip.fixed_camera and not clip.generated


def cache_key(spec: GeneratedSpec) -> str:
    """The folder a generated clip is kept in between runs: it changes with the spec and with
    the generator's code, so a clip made by an older generator is never reused."""
    code = Path(synthetic.__file__).read_bytes()
    return hashlib.sha1(repr(spec).encode() + code).hexdigest()[:8]


def synthetic_clip(spec: GeneratedSpec) -> "SyntheticClip | Spliced":
    """The generated clip ``spec`` describes, with its ground truth (not rendered): one
    :class:`SyntheticClip`, or with ``spec.then`` a :class:`Spliced` one (a scene cut)."""
    clip = make_clip(spec.width, spec.height, spec.frames, spec.shake_px, spec.shake_deg,
                     spec.pan, objects=spec.objects, seed=spec.seed, sway_px=spec.sway_px,
                     subject_area=spec.subject_area, subject_busy=spec.subject_busy,
                     background_contrast=spec.background_contrast)
    if spec.cross_border:
        clip.objects[:spec.objects] = crossing(clip.objects[:spec.objects], spec.width,
                                               spec.height, spec.frames)
    if spec.then is None:
        return clip
    rest = synthetic_clip(dataclasses.replace(spec.then, width=spec.width, height=spec.height))
    return Spliced([clip, *(rest.parts if isinstance(rest, Spliced) else [rest])])


def crossing(objects: list, width: int, height: int, frames: int) -> list:
    """The generator's moving objects made to cross the frame's border: each travels from
    mostly outside one side to mostly outside the other during the clip (every third one
    vertically, the others horizontally, alternating directions), so it enters and leaves
    across the border, where a fill from neighbouring frames would show it out of place."""
    moved = []
    for index, obj in enumerate(objects):
        h, w = obj.mask.shape
        direction = 1 if index % 2 == 0 else -1
        vertical = index % 3 == 2
        reach = 0.9 * ((height + h) if vertical else (width + w)) / 2.0
        start, velocity = np.array(obj.start, float), np.zeros(2)
        axis = 1 if vertical else 0
        start[axis] = -direction * reach
        velocity[axis] = direction * 2 * reach / max(frames - 1, 1)
        velocity[1 - axis] = obj.velocity[1 - axis] if not vertical else 0.0
        moved.append(dataclasses.replace(obj, start=start, velocity=velocity))
    return moved


@dataclass
class Spliced:
    """Generated clips played one after the other (a scene cut between each), as one clip: the
    parts' frames, poses and intended poses in sequence (each part's relative to its own first
    frame: no accumulated truth crosses a cut)."""

    parts: list[SyntheticClip]

    def __post_init__(self):
        first = self.parts[0]
        self.width, self.height, self.fps = first.width, first.height, first.fps
        self.starts = np.cumsum([0] + [len(part) for part in self.parts])
        self.poses = np.concatenate([part.poses for part in self.parts])
        self.intended = np.concatenate([part.intended for part in self.parts])

    def __len__(self) -> int:
        return int(self.starts[-1])

    def part(self, index: int) -> tuple[SyntheticClip, int]:
        """The part frame ``index`` belongs to, and its index there."""
        which = int(np.searchsorted(self.starts, index, side="right")) - 1
        return self.parts[which], index - int(self.starts[which])

    @property
    def cuts(self) -> list[int]:
        """The first frame of every part after the first."""
        return [int(start) for start in self.starts[1:-1]]

    def frame(self, index: int) -> np.ndarray:
        part, local = self.part(index)
        return part.frame(local)

    def frames(self):
        for index in range(len(self)):
            yield self.frame(index)

    def object_mask(self, index: int) -> np.ndarray:
        part, local = self.part(index)
        return part.object_mask(local)

    def replaced(self, **changes) -> "Spliced":
        """Every part with ``changes`` (:func:`dataclasses.replace`); ``poses=None`` stands for
        each part's own intended poses (the clean rendering)."""
        return Spliced([dataclasses.replace(part, **{k: (part.intended if k == "poses" and v is
                                                          None else v)
                                                      for k, v in changes.items()})
                        for part in self.parts])


def part_at(clip, index: int) -> tuple[SyntheticClip, int]:
    """The :class:`SyntheticClip` showing frame ``index`` of ``clip`` (itself, or a part of a
    :class:`Spliced` one) and the frame's index in it."""
    return clip.part(index) if isinstance(clip, Spliced) else (clip, index)


def true_boxes(clip, index: int) -> list[tuple[float, float, float, float]]:
    """(x0, y0, x1, y1), top-left-origin pixels of the input frame, of every moving object and
    the followed subject at frame ``index``, where the generator pastes it: not clipped to the
    frame (an object half outside the frame is whole here), including the ones out of view."""
    part, local = part_at(clip, index)
    boxes = []
    for obj in part.objects:
        h, w = obj.mask.shape
        centre = obj.start + obj.velocity * local
        left = centre[0] + (part.width - 1) / 2.0 - (w - 1) / 2.0
        top = centre[1] + (part.height - 1) / 2.0 - (h - 1) / 2.0
        boxes.append((float(left), float(top), float(left + w), float(top + h)))
    return boxes


def generate(spec: GeneratedSpec, folder: Path) -> BenchClip:
    """Render ``spec`` to ``folder/<name>.mp4`` (reused if already there) with its ground truth.
    A spliced clip (``spec.then``: a scene cut) has no true accumulated poses and no intended
    motion the output's residual could be scored against."""
    synthetic = synthetic_clip(spec)
    path = folder / f"{spec.name}.mp4"
    if not path.exists():
        folder.mkdir(parents=True, exist_ok=True)
        _encode_frames(synthetic, path)
    spliced = isinstance(synthetic, Spliced)
    parts = synthetic.parts if spliced else [synthetic]
    boxes = []
    for part in parts:
        alone = [dataclasses.replace(part, objects=[obj]) for obj in part.objects]
        boxes += [[_box(mask) for mask in (one.object_mask(index) for one in alone)
                   if mask.any()] for index in range(len(part))]
    clean = synthetic.replaced(poses=None, objects=[]) if spliced else \
        dataclasses.replace(synthetic, poses=synthetic.intended, objects=[])
    return BenchClip(spec.name, path, synthetic.fps, spec.width, spec.height, len(synthetic),
                     fixed_camera=spec.intended == "still" and not spliced, generated=True,
                     true_poses=None if spliced else synthetic.poses,
                     intended=None if spliced else spec.intended, role=spec.role,
                     clean=clean, object_boxes=boxes, truth=synthetic)


def _box(mask: np.ndarray) -> tuple[int, int, int, int]:
    """(x0, y0, x1, y1) of a mask's true pixels."""
    rows, columns = np.nonzero(mask)
    return int(columns.min()), int(rows.min()), int(columns.max()) + 1, int(rows.max()) + 1


def _encode_frames(synthetic, path: Path) -> None:
    """Pipe raw BGR frames into ffmpeg: libx264 crf 12, yuv420p, constant frame rate (through
    PyAV's own FFmpeg, with the same settings, where no ``ffmpeg`` is on the PATH)."""
    partial = path.with_suffix(".partial.mp4")
    if shutil.which("ffmpeg") is None:
        _encode_frames_pyav(synthetic, partial)
        partial.rename(path)
        return
    command = ["ffmpeg", "-v", "error", "-y", "-f", "rawvideo", "-pix_fmt", "bgr24", "-s",
               f"{synthetic.width}x{synthetic.height}", "-r", str(synthetic.fps), "-i", "-",
               "-c:v", "libx264", "-preset", "medium", "-crf", "12", "-pix_fmt", "yuv420p",
               str(partial)]
    encoder = subprocess.Popen(command, stdin=subprocess.PIPE)
    try:
        for frame in synthetic.frames():
            encoder.stdin.write(np.ascontiguousarray(frame).tobytes())
    finally:
        encoder.stdin.close()
        if encoder.wait() != 0:
            partial.unlink(missing_ok=True)
            raise RuntimeError(f"ffmpeg failed writing {path}")
    partial.rename(path)


def _encode_frames_pyav(synthetic, path: Path) -> None:
    """:func:`_encode_frames` through PyAV: libx264 preset medium crf 12, yuv420p, BGR converted
    as ffmpeg's rawvideo input is (swscale's defaults, BT.601 limited range)."""
    import av
    from fractions import Fraction

    try:
        with av.open(str(path), "w") as out:
            video = out.add_stream("libx264", rate=Fraction(synthetic.fps).limit_denominator(1001),
                                   options={"crf": "12", "preset": "medium"})
            video.width, video.height, video.pix_fmt = synthetic.width, synthetic.height, "yuv420p"
            for frame in synthetic.frames():
                picture = av.VideoFrame.from_ndarray(np.ascontiguousarray(frame), format="bgr24")
                for packet in video.encode(picture.reformat(format="yuv420p")):
                    out.mux(packet)
            for packet in video.encode(None):
                out.mux(packet)
    except BaseException:
        path.unlink(missing_ok=True)
        raise
