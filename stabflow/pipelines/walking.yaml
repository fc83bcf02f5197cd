# Walking or running with the camera: a strong bounce every step. The path is smoothed over
# longer (1.5 s) and corrections stay inside a crop window chosen over time from what the
# bounce needs (auto_crop), up to 25 %; the output has no border.
stages:
  smoother: {name: kalman, mode: rts, window: 72, strength: 1.5, max_crop: 0.25, auto_crop: 0.35}
  compensator: {name: warp, framing: adaptive}
  fill: blur
