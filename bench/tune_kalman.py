"""Tune the ``kalman`` smoother's strength on synthetic camera paths; ``gaussian`` and ``l1`` at
their defaults beside it.

Score: RMS of (desired − intended) over paths with i.i.d. shake (4 px, 1°) on top of a still
camera, a linear pan, a pan that starts and stops, and a slow sway; 300 frames at 30 fps,
3 seeds each; and the jitter left (RMS of the desired path's second difference in x and y; the
shake alone has 13.9 px).

Then the bench's generated followed-subject clips (:mod:`bench.clips`) with their true camera
path given to the default pipeline's smoother, as it is, with straight ends, and at other
strengths and models (with the default's ends): the background residual
(:func:`bench.metrics.path_residual`) the smoother alone leaves, against the bench's limit.

Then the swaying followed-subject clip at other lengths, with the default's and the full-frame
preset's smoothers: how much of that residual the clip's ends leave (where the smoother sees
one side only and its forecast has too little clip to be tested) and how much its middle.
Run: ``.venv/bin/python bench/tune_kalman.py [paths|followed|lengths]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from fractions import Fraction
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from stabflow import Chain, RigidTransform  # noqa: E402
from stabflow.metrics import jitter  # noqa: E402
from stabflow.media import VideoStream  # noqa: E402
from stabflow.stage import Caps  # noqa: E402
from stabflow_plugins.gaussian import GaussianSmoother  # noqa: E402
from stabflow_plugins.kalman import KalmanSmoother  # noqa: E402
from stabflow_plugins.l1 import L1Smoother  # noqa: E402

from bench.analysis_speed import pipeline_from_spec  # noqa: E402
from bench.clips import generated_specs, synthetic_clip  # noqa: E402
from bench.metrics import path_residual  # noqa: E402
from bench.report import MAX_BACKGROUND_PX  # noqa: E402

N = 300
FPS = 30
VIDEO = VideoStream(640, 360, Fraction(FPS), Fraction(1, FPS), "yuv420p")


def smoothed(smoother, path: np.ndarray, video: VideoStream = VIDEO,
             kind=RigidTransform) -> np.ndarray:
    """The desired path ``smoother`` makes of ``path``, started and pushed as a run does it
    (:meth:`stabflow.Chain.smooth_path`)."""
    chain = Chain({"smoother": smoother}, transform=kind)
    chain.start(video)
    return chain.smooth_path(path)


def intended_paths() -> dict[str, np.ndarray]:
    t = np.arange(N, dtype=np.float64)
    paths = {"still": np.zeros((N, 3))}
    paths["pan"] = np.column_stack([2.0 * t, -1.0 * t, np.zeros(N)])
    ramp = np.clip(t - 100, 0, 100) * 3.0  # still, pan 3 px/frame, still
    paths["start-stop"] = np.column_stack([ramp, 0.5 * ramp, np.zeros(N)])
    paths["sway"] = np.column_stack([60 * np.sin(t / 40), 30 * np.sin(t / 25),
                                     np.radians(3) * np.sin(t / 60)])
    return paths


def score(make, seeds=(0, 1, 2)) -> dict[str, tuple[float, float, float]]:
    """Per path: RMS translation error (px), RMS rotation error (degrees), jitter (px)."""
    results = {}
    for name, intended in intended_paths().items():
        errors, jitters = [], []
        for seed in seeds:
            rng = np.random.default_rng(seed)
            shaken = intended + rng.normal(size=(N, 3)) * [4.0, 4.0, np.radians(1.0)]
            desired = smoothed(make(), shaken)
            errors.append(desired - intended)
            jitters.append(np.sum(np.diff(desired[:, :2], 2, axis=0) ** 2, axis=1))
        errors = np.concatenate(errors)
        results[name] = (float(np.sqrt((errors[:, :2] ** 2).sum(1).mean())),
                         float(np.degrees(np.sqrt((errors[:, 2] ** 2).mean()))),
                         float(np.sqrt(np.concatenate(jitters).mean())))
    return results


def show(label: str, result: dict) -> None:
    px, deg, jitter = (np.mean([r[i] for r in result.values()]) for i in range(3))
    print(f"  {label:<22} mean {px:5.2f} px {deg:5.3f}° jitter {jitter:5.3f}  " +
          "  ".join(f"{name} {p:5.2f}/{d:5.3f}" for name, (p, d, _) in result.items()))


def by_strength() -> None:
    for mode in ("causal", "rts"):
        print(f"kalman mode {mode}: by strength (s); per path px / °")
        for strength in (0.25, 0.5, 0.75, 1.0, 1.25, 1.5, 2.0, 3.0):
            smoother = KalmanSmoother(mode=mode, strength=strength)
            smoother.start(Caps(VIDEO))
            label = f"{strength:g} s (q_x {smoother._q('x'):.2g})"
            show(label, score(lambda: KalmanSmoother(mode=mode, strength=strength)))
    print("the others, at their defaults")
    show("gaussian", score(GaussianSmoother))
    show("l1 (max_crop 0.1)", score(L1Smoother))


def desired_path(spec: str, clip) -> np.ndarray:
    """The desired path the smoother of ``spec`` (a preset, then ``:key=value,...``) makes of
    ``clip``'s true camera path, pushed pose by pose as the runner pushes them."""
    return smoothed(pipeline_from_spec(spec).build("smoother"), clip.poses, clip.stream(),
                    clip.kind)


def followed_subject() -> None:
    """Per setting, each followed-subject clip's smoother-alone background residual and the
    worst of them; then what the bench's jitter-out figure says of an output that follows a
    swaying clip's intended motion exactly."""
    specs = [spec for spec in generated_specs(False, False) if spec.subject_area]
    clips = {spec.name: synthetic_clip(spec) for spec in specs}
    print(f"followed-subject clips, true camera path in: background residual (px) the smoother "
          f"alone leaves (limit {MAX_BACKGROUND_PX})")
    print(f"  {'setting':<34}" + "".join(f"{name[len('gen_follow_'):]:>12}" for name in clips)
          + f"{'worst':>8}")
    settings = [("default", "default"),
                ("default, ends straight", "default:smoother.ends=straight")]
    for model in ("constant-velocity", "constant-acceleration"):
        for strength in np.arange(0.5, 1.25, 0.1):
            keys = [f"smoother.strength={strength:.1f}"] + [f"smoother.model_{axis}={model}"
                                                           for axis in ("x", "y", "theta")]
            settings.append((f"{model} {strength:.1f} s", "default:" + ",".join(keys)))
    best = None
    for label, spec in settings:
        residuals = [path_residual(desired_path(spec, clip), clip.intended, clip.fps)
                     for clip in clips.values()]
        print(f"  {label:<34}" + "".join(f"{r:12.3f}" for r in residuals)
              + f"{max(residuals):8.3f}")
        best = min(best or (np.inf, ""), (max(residuals), label))
    print(f"  least worst: {best[1]}, {best[0]:.3f} px")
    for spec in specs:
        if spec.intended != "sway":
            continue  # still or a linear pan: the intended motion has no jitter
        clip = clips[spec.name]
        desired = desired_path("default", clip)
        print(f"{spec.name}: jitter (px, the bench's jitter-out measure) of the intended motion "
              f"{jitter(clip.intended, clip.fps)[0]:.3f}, of the default's desired path "
              f"{jitter(desired, clip.fps)[0]:.3f}")


def by_length(lengths=(150, 300, 600), presets=("default", "full")) -> None:
    """The swaying followed-subject clips at ``lengths`` frames, smoothed by each preset's
    smoother from their true path: the background residual the smoother alone leaves, over
    the whole clip and without its first and last two seconds (its middle)."""
    specs = [spec for spec in generated_specs(False, False)
             if spec.subject_area and spec.intended == "sway"]
    print(f"swaying followed-subject clips by length, true camera path in: background residual "
          f"(px) the smoother alone leaves, whole clip / middle (limit {MAX_BACKGROUND_PX})")
    for spec in specs:
        for frames in lengths:
            clip = synthetic_clip(dataclasses.replace(spec, frames=frames))
            cells = []
            for preset in presets:
                desired = desired_path(preset, clip)
                middle = slice(2 * round(clip.fps), frames - 2 * round(clip.fps))
                whole = path_residual(desired, clip.intended, clip.fps)
                inner = path_residual(desired[middle], clip.intended[middle], clip.fps)
                cells.append(f"{preset} {whole:.2f} / {inner:.2f}")
            print(f"  {spec.name} {frames} frames: " + "   ".join(cells), flush=True)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("part", nargs="?", choices=("paths", "followed", "lengths"),
                        help="only the synthetic paths by strength, or only the followed-subject "
                        "clips (default: both)")
    args = parser.parse_args(argv)
    if args.part in (None, "paths"):
        by_strength()
    if args.part in (None, "followed"):
        followed_subject()
    if args.part in (None, "lengths"):
        by_length()


if __name__ == "__main__":
    main()
