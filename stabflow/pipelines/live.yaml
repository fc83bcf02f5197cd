# Live video (a camera, a network stream, a pipe from another program): one pass, each frame
# encoded 11 frames after it arrives (0.37 s at 30 fps). Corners tracked by Lucas-Kanade (klt)
# on a small proxy and a robust rigid fit, as in fast; the Kalman smoother sees 10 future frames
# (it leaves more slow shake than the presets that wait longer) and keeps its corrections inside
# a fixed 10 % crop window, which the warp's fixed zoom hides (framing: window), so no frame
# shows a border; x264 encodes each frame as it comes (zerolatency: no frames held for its own
# lookahead). `--set smoother.mode=causal` waits for no future frame (latency 0).
analysis:
  memory: 256  # the 11 frames held, and the queues, at up to 4K
  width: 320
stages:
  features: {name: klt, max_features: 400, window: 11, levels: 2}
  clusterer: ransac
  motion: rigid
  smoother: {name: kalman, mode: rts, window: 10, strength: 0.8, max_crop: 0.1}
  compensator: {name: warp, framing: window}
  fill: blur
  sink: {name: av, preset: veryfast, options: {tune: zerolatency}}
