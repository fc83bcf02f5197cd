# Walking or running with the camera: a strong bounce every step. The path is smoothed over
# longer (1.5 s) and corrections may use a 15 % crop window; the output has no border.
stages:
  smoother: {name: kalman, mode: rts, window: 72, strength: 1.5, max_crop: 0.15}
  compensator: {name: warp, framing: adaptive}
  fill: blur
