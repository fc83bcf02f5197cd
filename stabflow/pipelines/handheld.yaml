# Handheld footage held fairly steady or moving slowly (a person filming a scene): a gentler
# correction than the default that keeps more of the picture. Corrections stay inside a 6 % crop
# window, so the output has no border.
stages:
  smoother: {name: kalman, mode: rts, window: 48, strength: 1.0, max_crop: 0.06}
  compensator: {name: warp, framing: adaptive}
  fill: blur
