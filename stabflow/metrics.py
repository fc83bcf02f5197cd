"""Neutral measures of a stabilized video, computed the same way whichever tool made it
(``stabflow metrics IN OUT``; the benchmark uses the same functions).

Nothing here uses stabflow's estimator: the motion *seen in a video* is measured with OpenCV's
corner tracker (Shi-Tomasi corners per cell of a grid, pyramidal Lucas-Kanade with a
forward-backward check) and a RANSAC similarity fit, so outputs of stabflow, vid.stab or
anything else are judged by the same third party. The measures:

- ITF (the paper's Table I): mean PSNR of consecutive luma frames;
- jitter: RMS of the picture's motion at the frame's centre (each frame pair's centre shift
  and roll, summed) minus its 1-second moving average, px (:func:`jitter`);
- stability (Liu et al., "Bundled camera paths for video stabilization", SIGGRAPH 2013): the
  share of the inter-frame motion's spectral energy in its lowest frequencies (the 2nd to 6th
  of the FFT), for translation and rotation; 1 is perfectly smooth (:func:`stability`);
- framing (:func:`framing`): each output frame mapped back into its input frame, the border
  share (output showing none of this input frame), the field of view kept (the cropping
  ratio), and the distortion (the ratio of the smaller to the larger singular value of the
  mapping's linear part, 1 for none).

Conventions match :mod:`stabflow.geometry`: centre-origin pixels, y down, θ in radians, and an
accumulated path ``path[t] = motion_t @ path[t-1]`` with ``path[0]`` the identity.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path

import av
import cv2
import numpy as np

from .errors import MediaError, UsageError, check_stop
from .geometry import RigidTransform, area_inside

#: Fraction of width/height left out on every side for the cropped ITF and for feature search.
MARGIN = 0.10
#: Frames wider than this are downscaled (area) before motion tracking, to keep 1080p cheap.
TRACK_WIDTH = 960
#: Luma at or below this is treated as border fill (stabflow's black is 16) when tracking.
BORDER_LUMA = 24


@dataclass
class VideoMeasure:
    """What one decode of a video yields."""

    frames: int
    itf: float  # dB, whole frames, mean PSNR of consecutive frames (identical pairs skipped)
    itf_crop: float  # dB, the same inside the MARGIN crop
    identical_pairs: int  # consecutive frames that are bit-identical (duplicated frames)
    path: np.ndarray = field(repr=False)  # (N, 3) neutral accumulated camera path
    centre_path: np.ndarray = field(repr=False)  # (N, 3) the picture's motion at the centre
    lost: int = 0  # frame pairs where the neutral estimator found no motion (identity used)


def measure_video(path: Path, stop=None, part=np.s_[:, :]) -> VideoMeasure:
    """Decode ``path`` once: ITF (whole and cropped) and the neutral camera path, twice over.

    ``path`` accumulates the frame-to-frame similarities, in the runner's convention (so it
    compares with a camera path). ``centre_path`` sums each frame pair's shift of the frame's
    centre and its roll: the motion a viewer sees, which jitter and stability score. The two
    differ once the picture has moved away from frame 0's centre: in the accumulated path a roll
    or a zoom about the current centre also moves that offset, by roll × offset or zoom change ×
    offset (a 1 % zoom on a 400 px pan: 4 px), which nobody sees as shake. ``stop``: as for
    :func:`luma_frames`; ``part``: the rows and columns of each frame measured."""
    psnr_whole, psnr_crop, identical, lost = [], [], 0, 0
    poses = [np.eye(3)]
    centre = [np.zeros(3)]
    previous = None
    for luma in luma_frames(path, stop, part):
        if previous is not None:
            whole, crop = _psnr(previous, luma), _psnr(_crop(previous), _crop(luma))
            if whole is None:
                identical += 1
            else:
                psnr_whole.append(whole)
                psnr_crop.append(crop if crop is not None else whole)
            motion = frame_motion(previous, luma)
            lost += motion is None
            motion = np.eye(3) if motion is None else motion
            poses.append(motion @ poses[-1])
            centre.append(centre[-1] + RigidTransform.from_params(motion).vector)
        previous = luma
    return VideoMeasure(len(poses), float(np.mean(psnr_whole)) if psnr_whole else float("nan"),
                        float(np.mean(psnr_crop)) if psnr_crop else float("nan"), identical,
                        np.array([RigidTransform.from_params(p).vector for p in poses]),
                        np.array(centre), lost)


def luma_frames(path: Path, stop=None, part=np.s_[:, :]):
    """The Y plane of every decoded frame, uint8 (H, W), or its ``part`` (rows, columns): no
    colour conversion or range change. Once ``stop`` (as for
    :func:`stabflow.errors.check_stop`) is set, the next frame raises
    :class:`~stabflow.errors.Stopped`."""
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        stream.thread_type = "AUTO"
        for frame in container.decode(stream):
            check_stop(stop)
            if frame.format.name not in ("yuv420p", "yuvj420p", "yuv422p", "yuv444p", "gray"):
                frame = frame.reformat(format="yuv420p")
            plane = frame.planes[0]
            rows = np.frombuffer(plane, np.uint8).reshape(plane.height, plane.line_size)
            yield np.ascontiguousarray(rows[:, : plane.width][part])


def _crop(image: np.ndarray) -> np.ndarray:
    h, w = image.shape
    dy, dx = int(h * MARGIN), int(w * MARGIN)
    return image[dy: h - dy, dx: w - dx]


def _psnr(a: np.ndarray, b: np.ndarray) -> float | None:
    """PSNR in dB of two 8-bit images; None when they are identical (PSNR infinite)."""
    mse = np.mean((a.astype(np.float32) - b.astype(np.float32)) ** 2)
    return None if mse == 0 else float(10 * np.log10(255.0 ** 2 / mse))


def frame_motion(previous: np.ndarray, current: np.ndarray) -> np.ndarray | None:
    """3x3 similarity mapping ``previous``'s centre-origin points to ``current``'s, or None.

    Frames wider than TRACK_WIDTH are tracked downscaled. Corners are searched inside the MARGIN crop and away from border fill, so the black edges a
    stabilizer leaves do not get tracked as scene points.
    """
    previous, current, scale = _for_tracking(previous, current)
    h, w = previous.shape
    mask = np.zeros_like(previous)
    dy, dx = int(h * MARGIN), int(w * MARGIN)
    mask[dy: h - dy, dx: w - dx] = 255
    mask[cv2.dilate((previous <= BORDER_LUMA).astype(np.uint8), np.ones((15, 15))) > 0] = 0
    tracked = track(previous, current, mask, 400, max(8, round(w / 80)), window=15, levels=3)
    if tracked is None:
        return None
    corners, tracked = tracked
    centre = np.array([(w - 1) / 2.0, (h - 1) / 2.0], np.float32)
    src, dst = corners - centre, tracked - centre
    matrix, _ = cv2.estimateAffinePartial2D(src, dst, method=cv2.RANSAC,
                                            ransacReprojThreshold=1.0, maxIters=4000,
                                            confidence=0.999, refineIters=20)
    if matrix is None:
        return None
    matrix[:, 2] *= scale  # back to full-resolution pixels (the linear part is scale-free)
    return np.vstack([matrix, [0.0, 0.0, 1.0]])


def _for_tracking(a: np.ndarray, b: np.ndarray):
    """Both frames downscaled (area) to TRACK_WIDTH if wider, and the scale factor undone later."""
    if a.shape[1] <= TRACK_WIDTH:
        return a, b, 1.0
    scale = a.shape[1] / TRACK_WIDTH
    size = (TRACK_WIDTH, round(a.shape[0] / scale))
    return (*(cv2.resize(im, size, interpolation=cv2.INTER_AREA) for im in (a, b)), scale)


TRACK_GRID = 4  # corners are found per cell of a TRACK_GRID x TRACK_GRID grid


def _corners(a: np.ndarray, mask: np.ndarray, count: int, spacing: int) -> np.ndarray | None:
    """Up to ``count`` Shi-Tomasi corners of ``a`` inside ``mask``, an equal share from each
    cell of a grid, each cell with its own quality threshold: a high-contrast subject cannot
    push a low-contrast scene's corners below a frame-wide threshold, so RANSAC sees the scene
    (frame-wide thresholds made the tracker follow the drone of drone_follow_square)."""
    h, w = a.shape
    found = []
    for row in range(TRACK_GRID):
        for column in range(TRACK_GRID):
            y0, y1 = row * h // TRACK_GRID, (row + 1) * h // TRACK_GRID
            x0, x1 = column * w // TRACK_GRID, (column + 1) * w // TRACK_GRID
            cell = cv2.goodFeaturesToTrack(a[y0:y1, x0:x1], count // TRACK_GRID ** 2, 0.01,
                                           spacing, mask=np.ascontiguousarray(mask[y0:y1, x0:x1]),
                                           blockSize=7)
            if cell is not None:
                found.append(cell + np.array([x0, y0], np.float32))
    return np.concatenate(found) if found else None


def track(a: np.ndarray, b: np.ndarray, mask: np.ndarray, count: int, spacing: int,
           window: int, levels: int):
    """Corners of ``a`` (inside ``mask``, :func:`_corners`) and where pyramidal Lucas-Kanade
    finds them in ``b``, kept where tracking back lands within half a pixel; None with fewer
    than 12."""
    corners = _corners(a, mask, count, spacing)
    if corners is None or len(corners) < 12:
        return None
    size = (window, window)
    tracked, status, _ = cv2.calcOpticalFlowPyrLK(a, b, corners, None, winSize=size,
                                                  maxLevel=levels)
    back, back_status, _ = cv2.calcOpticalFlowPyrLK(b, a, tracked, None, winSize=size,
                                                    maxLevel=levels)
    good = (status[:, 0] == 1) & (back_status[:, 0] == 1) & \
        (np.linalg.norm((back - corners)[:, 0], axis=1) < 0.5)
    if np.count_nonzero(good) < 12:
        return None
    return corners[good, 0], tracked[good, 0]


def moving_average(values: np.ndarray, window: int) -> np.ndarray:
    """Centred moving average along axis 0. The ends are padded by point reflection, which
    continues a straight line exactly, so a steady pan is not mistaken for jitter at the ends."""
    half = max(0, min(int(window) // 2, len(values) - 1))
    if half == 0:
        return values.copy()
    padded = np.pad(values, [(half, half), (0, 0)], mode="reflect", reflect_type="odd")
    kernel = np.ones(2 * half + 1) / (2 * half + 1)
    return np.column_stack([np.convolve(padded[:, i], kernel, mode="valid")
                            for i in range(values.shape[1])])


def jitter(path: np.ndarray, fps: float) -> tuple[float, float]:
    """Residual jitter of an (x, y, θ) path (a video's :attr:`VideoMeasure.centre_path`): RMS
    of (path − its 1-second moving average), as (translation px over both axes, rotation
    degrees)."""
    path = path.copy()
    path[:, 2] = np.unwrap(path[:, 2])
    shake = path - moving_average(path, round(fps))
    return (float(np.sqrt(np.mean(np.sum(shake[:, :2] ** 2, axis=1)))),
            float(np.degrees(np.sqrt(np.mean(shake[:, 2] ** 2)))))


@dataclass
class Framing:
    """How much of each output frame shows the current input frame, and how much of the input
    it shows, from the input-to-output mapping the neutral tracker measures frame by frame."""

    # Share of output pixels that show no part of the current input frame: a border, or what a
    # fill gave them (from other frames, or a guess); the neutral tracker cannot tell which.
    border_mean: float
    border_max: float
    fov_mean: float  # share of the input frame that the output shows
    fov_min: float
    lost: int = 0  # frames where no mapping was found (left out of the figures)
    distortion_min: float = 1.0  # worst frame: smaller / larger singular value, 1 for none


def framing(source: Path, output: Path, every: int = 1, stop=None,
            parts=(np.s_[:, :], np.s_[:, :])) -> Framing | None:
    """Track each output frame back into the input frame it came from (same index): the
    similarity ``M`` with ``input = M(output)``. Output pixels whose ``M`` image lies outside
    the input are border (black, replicated, kept from earlier frames or blurred: none shows
    this frame); the input's area covered by ``M(output frame)`` is the field of view kept.
    Frames whose mapping cannot be found are counted in ``lost`` and left out. ``stop``: as for
    :func:`luma_frames`; ``parts``: the part of each frame of the source and of the output
    compared (:func:`matching_parts`)."""
    borders, fovs, distortions, lost = [], [], [], 0
    for index, (original, shown) in enumerate(zip(luma_frames(source, stop, parts[0]),
                                                  luma_frames(output, part=parts[1]))):
        if index % every or original.shape != shown.shape:
            continue
        mapped = _output_to_input(shown, original)
        if mapped is None:
            lost += 1
            continue
        mapping, distortion = mapped
        border, fov = _coverage(mapping, original.shape[1], original.shape[0])
        borders.append(border)
        fovs.append(fov)
        distortions.append(distortion)
    if not borders:
        return None
    return Framing(float(np.mean(borders)), float(np.max(borders)), float(np.mean(fovs)),
                   float(np.min(fovs)), lost, float(np.min(distortions)))


def _output_to_input(shown: np.ndarray,
                     original: np.ndarray) -> tuple[np.ndarray, float] | None:
    """The 3x3 similarity taking output pixel coordinates to input pixel coordinates (top-left
    origin), from corners of the output's centre tracked into the input, and the distortion of
    a homography fitted to the same points (smaller over larger singular value of its linear
    part); None if unreliable."""
    shown, original, scale = _for_tracking(shown, original)
    h, w = shown.shape
    mask = np.zeros_like(shown)
    dy, dx = int(h * 0.2), int(w * 0.2)
    mask[dy: h - dy, dx: w - dx] = 255  # the centre: always real picture, whatever the border
    tracked = track(shown, original, mask, 300, max(6, round(w / 80)), window=21, levels=4)
    if tracked is None:
        return None
    matrix, inliers = cv2.estimateAffinePartial2D(*tracked, method=cv2.RANSAC,
                                                  ransacReprojThreshold=1.0)
    if matrix is None or np.count_nonzero(inliers) < 12:
        return None
    homography, _ = cv2.findHomography(*tracked, cv2.RANSAC, 1.0)
    distortion = 1.0
    if homography is not None:
        low, high = np.linalg.svd(homography[:2, :2] / homography[2, 2], compute_uv=False)[::-1]
        distortion = float(low / high)
    to_full = np.diag([scale, scale, 1.0])
    return to_full @ np.vstack([matrix, [0.0, 0.0, 1.0]]) @ np.linalg.inv(to_full), distortion


def _coverage(mapping: np.ndarray, width: int, height: int) -> tuple[float, float]:
    """(border share of the output, share of the input shown) for ``input = mapping(output)``."""
    frame = np.array([[0, 0], [width, 0], [width, height], [0, height]], np.float64)
    shown_in_input = cv2.perspectiveTransform(frame[None], mapping)[0]
    input_in_output = cv2.perspectiveTransform(frame[None], np.linalg.inv(mapping))[0]
    area = float(width * height)
    covered = area_inside(input_in_output, width, height) / area
    shown = area_inside(shown_in_input, width, height) / area
    return max(0.0, 1.0 - covered), min(1.0, shown)


#: Stability: the FFT bins (2nd to 6th, the DC term being the 1st) whose energy counts as smooth.
LOW_FREQUENCIES = slice(1, 6)
#: Frame-to-frame motion below these (RMS about its mean) is the tracker's noise on a still
#: component, whose spectrum is white whatever the video: such a component scores 1.
STILL_PX, STILL_RAD = 0.05, np.radians(0.01)


def stability(centre_path: np.ndarray) -> tuple[float, float]:
    """Liu et al.'s stability score of a video's :attr:`VideoMeasure.centre_path`, (translation,
    rotation): for each of the frame-to-frame dx, dy and dθ, the share of its spectral energy
    (DC left out) in the 2nd to 6th FFT bins; translation takes the lower of dx and dy. 1: all
    the motion is slow (or there is none: :data:`STILL_PX`, :data:`STILL_RAD`)."""
    motion = np.diff(centre_path, axis=0)
    if len(motion) < 8:
        return float("nan"), float("nan")

    def score(series: np.ndarray, still: float) -> float:
        varying = series - series.mean()
        if np.sqrt(np.mean(varying ** 2)) < still:
            return 1.0  # nothing moves but the tracker's noise: nothing to smooth
        energy = np.abs(np.fft.rfft(varying)) ** 2
        return float(energy[LOW_FREQUENCIES].sum() / energy[1:].sum())

    return (min(score(motion[:, 0], STILL_PX), score(motion[:, 1], STILL_PX)),
            score(motion[:, 2], STILL_RAD))


@dataclass
class Comparison:
    """``stabflow metrics IN OUT``: the input's and the output's measures side by side."""

    frames_in: int
    frames_out: int
    itf_in: float
    itf_out: float
    jitter_in_px: float
    jitter_out_px: float
    stability_in: tuple[float, float]  # (translation, rotation)
    stability_out: tuple[float, float]
    framing: Framing | None
    side_by_side: bool = False  # the output shows the input on its left: its right half measured

    def as_dict(self) -> dict:
        return asdict(self)

    def lines(self) -> list[str]:
        def pair(a, b, digits=2):
            return f"{a:.{digits}f} -> {b:.{digits}f}"

        out = [f"frames      {self.frames_in} -> {self.frames_out}"
               + (" (side by side: the right half measured)" if self.side_by_side else ""),
               f"ITF         {pair(self.itf_in, self.itf_out)} dB "
               f"({self.itf_out - self.itf_in:+.2f} dB)",
               f"jitter      {pair(self.jitter_in_px, self.jitter_out_px)} px",
               f"stability   translation {pair(self.stability_in[0], self.stability_out[0])}, "
               f"rotation {pair(self.stability_in[1], self.stability_out[1])}"]
        if self.framing is not None:
            f = self.framing
            out += [f"cropping    {f.fov_mean:.3f} of the picture kept (worst frame "
                    f"{f.fov_min:.3f})",
                    f"not shown   {100 * f.border_mean:.2f} % of the output is not its frame's "
                    f"picture: border, or filled from other frames (worst frame "
                    f"{100 * f.border_max:.2f} %)",
                    f"distortion  {f.distortion_min:.3f} (worst frame; 1 is none)"]
        return out


def compare(source: Path, output: Path, stop=None) -> Comparison:
    """Measure ``source`` and its stabilized ``output`` (the same frames, in order; see
    :func:`matching_parts`). Once ``stop`` is set, the next frame decoded raises
    :class:`~stabflow.errors.Stopped`."""
    parts, side_by_side = matching_parts(source, output)
    before, after = measure_video(source, stop, parts[0]), measure_video(output, stop, parts[1])
    fps = _rate(source)
    return Comparison(before.frames, after.frames, before.itf, after.itf,
                      jitter(before.centre_path, fps)[0], jitter(after.centre_path, fps)[0],
                      stability(before.centre_path), stability(after.centre_path),
                      framing(source, output, stop=stop, parts=parts), side_by_side)


#: A sink pads or crops a size its chroma subsampling cannot hold by up to this many pixels
#: (a 4:1:1 width to a multiple of 4; 641x359 in 4:2:0 becomes 642x360 or 640x358).
SIZE_SLACK = 3


def matching_parts(source: Path, output: Path):
    """The parts (rows, columns) of the source's and the output's frames that show the same
    picture, and whether the output is side by side: the output's own size give or take the
    padding or cropping of an odd size (:data:`SIZE_SLACK`; the common top-left part compared),
    or twice its width with the input on the left (``stabflow run --side-by-side``: its right
    half compared). Anything else, or another frame count, is not a stabilized version of the
    source: a UsageError saying what differs, before any frame is decoded (frames are counted
    by their packets)."""
    (width, height, frames), (out_width, out_height, out_frames) = map(_shape, (source, output))
    side_by_side = abs(out_width - 2 * width) <= SIZE_SLACK
    left = width if side_by_side else 0
    differences = []
    if abs(out_height - height) > SIZE_SLACK or \
            not (side_by_side or abs(out_width - width) <= SIZE_SLACK):
        differences.append(f"{out_width}x{out_height} pictures, not {width}x{height} "
                           f"(or {2 * width}x{height} side by side)")
    if out_frames != frames:
        differences.append(f"{out_frames} frames, not {frames}")
    if differences:
        raise UsageError(f"{output}: not a stabilized version of {source}: "
                         f"{' and '.join(differences)}")
    rows, columns = min(height, out_height), min(width, out_width - left)
    return (np.s_[:rows, :columns], np.s_[:rows, left: left + columns]), side_by_side


def _shape(path: Path) -> tuple[int, int, int]:
    """A video's width, height and frame count (its video packets: demuxed, not decoded)."""
    with av.open(str(path)) as container:
        if not container.streams.video:
            raise MediaError(f"{path}: has no video stream")
        stream = container.streams.video[0]
        frames = sum(1 for packet in container.demux(stream) if packet.size)
        return stream.codec_context.width, stream.codec_context.height, frames


def _rate(path: Path) -> float:
    """The video's average frame rate (25 where the container does not say)."""
    with av.open(str(path)) as container:
        rate = container.streams.video[0].average_rate
    return float(rate) if rate else 25.0
