# Batch transcodes and live use, when speed matters more than the last tenth of a pixel: corners
# tracked by Lucas-Kanade (klt) on a small proxy instead of SIFT, the camera's motion chosen by a
# robust fit on points (ransac: no orientations needed), the rigid model, and one pass: the
# Kalman smoother sees a second of future frames and keeps its corrections inside a fixed 8 %
# crop window, which the warp's fixed zoom hides (framing: window), so no frame shows a border.
# `--set smoother.mode=causal` makes it live: nothing waits for future frames (latency 0).
analysis:
  width: 240
stages:
  features: {name: klt, max_features: 200, window: 11, levels: 2}
  clusterer: ransac
  motion: rigid
  smoother: {name: kalman, mode: rts, window: 24, strength: 0.8, max_crop: 0.08}
  compensator: {name: warp, framing: window, border: blur}
