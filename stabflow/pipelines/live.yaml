# Live video (a camera, a network stream, a pipe from another program): one pass, each frame
# encoded 14 frames after it arrives (0.47 s at 30 fps). Corners tracked by Lucas-Kanade (klt)
# on a small proxy and a robust rigid fit, as in fast; the Kalman smoother sees 12 future frames
# (it leaves more slow shake than the presets that wait longer) and keeps its corrections inside
# a fixed 10 % crop window, which the warp's fixed zoom hides (framing: window), so no frame
# shows a border. `--set smoother.mode=causal` waits for no future frame (latency 0).
analysis:
  width: 320
stages:
  features: {name: klt, max_features: 400, window: 11, levels: 2}
  clusterer: ransac
  motion: rigid
  smoother: {name: kalman, mode: rts, window: 12, strength: 0.8, max_crop: 0.1}
  compensator: {name: warp, framing: window}
  fill: blur
