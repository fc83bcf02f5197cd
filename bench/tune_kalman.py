"""Tune the ``kalman`` smoother's noise defaults on synthetic camera paths.

Score: RMS of (desired − intended) over paths with i.i.d. shake (4 px, 1°) on top of a still
camera, a linear pan, a pan that starts and stops, and a slow sway; 300 frames, 3 seeds each.
Run: ``.venv/bin/python bench/tune_kalman.py``.
"""

from __future__ import annotations

import numpy as np

from stabflow_plugins.kalman import KalmanSmoother

N = 300


def intended_paths() -> dict[str, np.ndarray]:
    t = np.arange(N, dtype=np.float64)
    paths = {"still": np.zeros((N, 3))}
    paths["pan"] = np.column_stack([2.0 * t, -1.0 * t, np.zeros(N)])
    ramp = np.clip(t - 100, 0, 100) * 3.0  # still, pan 3 px/frame, still
    paths["start-stop"] = np.column_stack([ramp, 0.5 * ramp, np.zeros(N)])
    paths["sway"] = np.column_stack([60 * np.sin(t / 40), 30 * np.sin(t / 25),
                                     np.radians(3) * np.sin(t / 60)])
    return paths


def score(props: dict, seeds=(0, 1, 2)) -> dict[str, tuple[float, float]]:
    """Per path: RMS translation error (px) and RMS rotation error (degrees)."""
    results = {}
    for name, intended in intended_paths().items():
        errors = []
        for seed in seeds:
            rng = np.random.default_rng(seed)
            shaken = intended + rng.normal(size=(N, 3)) * [4.0, 4.0, np.radians(1.0)]
            smoother = KalmanSmoother(**props)
            desired = [d for pose in shaken for d in smoother.push(pose)] + smoother.finish()
            errors.append(np.asarray(desired) - intended)
        errors = np.concatenate(errors)
        results[name] = (float(np.sqrt((errors[:, :2] ** 2).sum(1).mean())),
                         float(np.degrees(np.sqrt((errors[:, 2] ** 2).mean()))))
    return results


def main() -> None:
    for mode in ("causal", "rts"):
        print(f"mode {mode}: translation (q_x = q_y, r = 16)")
        for q in (1e-4, 1e-3, 3e-3, 1e-2, 3e-2, 0.1, 0.3):
            result = score({"mode": mode, "q_x": q, "q_y": q})
            mean = np.mean([px for px, _ in result.values()])
            print(f"  q={q:<7g} mean {mean:5.2f} px  " +
                  "  ".join(f"{name} {px:5.2f}" for name, (px, _) in result.items()))
        for model in ("constant-position", "constant-velocity"):
            print(f"mode {mode}: rotation ({model}, r_theta = 3e-4)")
            for q in (1e-10, 1e-9, 1e-8, 1e-7, 1e-6, 1e-5):
                result = score({"mode": mode, "model_theta": model, "q_theta": q})
                mean = np.mean([deg for _, deg in result.values()])
                print(f"  q_theta={q:<7g} mean {mean:5.3f} deg  " +
                      "  ".join(f"{name} {deg:5.3f}" for name, (_, deg) in result.items()))


if __name__ == "__main__":
    main()
