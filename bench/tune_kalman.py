"""Tune the ``kalman`` smoother's strength on synthetic camera paths; ``gaussian`` and ``l1`` at
their defaults beside it.

Score: RMS of (desired − intended) over paths with i.i.d. shake (4 px, 1°) on top of a still
camera, a linear pan, a pan that starts and stops, and a slow sway; 300 frames at 30 fps,
3 seeds each; and the jitter left (RMS of the desired path's second difference in x and y; the
shake alone has 13.9 px). Run: ``.venv/bin/python bench/tune_kalman.py``.
"""

from __future__ import annotations

from fractions import Fraction

import numpy as np

from stabflow.stage import Caps, VideoStream
from stabflow_plugins.gaussian import GaussianSmoother
from stabflow_plugins.kalman import KalmanSmoother
from stabflow_plugins.l1 import L1Smoother

N = 300
FPS = 30
CAPS = Caps(VideoStream(640, 360, Fraction(FPS), Fraction(1, FPS), "yuv420p"))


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
            smoother = make()
            smoother.start(CAPS)
            desired = np.array([d for pose in shaken for d in smoother.push(pose)] +
                               smoother.finish())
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


def main() -> None:
    for mode in ("causal", "rts"):
        print(f"kalman mode {mode}: by strength (s); per path px / °")
        for strength in (0.25, 0.5, 0.75, 1.0, 1.25, 1.5, 2.0, 3.0):
            smoother = KalmanSmoother(mode=mode, strength=strength)
            smoother.start(CAPS)
            label = f"{strength:g} s (q_x {smoother._q('x'):.2g})"
            show(label, score(lambda: KalmanSmoother(mode=mode, strength=strength)))
    print("the others, at their defaults")
    show("gaussian", score(GaussianSmoother))
    show("l1 (max_crop 0.1)", score(L1Smoother))


if __name__ == "__main__":
    main()
