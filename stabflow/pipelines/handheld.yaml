# Handheld footage held fairly steady or moving slowly (a person filming a scene): a gentler
# correction than the default that keeps more of the picture. Corrections stay inside a crop
# window chosen over time from what this passage's shake needs (auto_crop: under a Gaussian of
# σ 0.12 s, vid.stab's default smoothing), from 2 % in calm passages up to 12 %, so the output
# has no border.
stages:
  smoother: {name: kalman, mode: rts, window: 48, strength: 1.0, max_crop: 0.12, auto_crop: 0.12}
  compensator: {name: warp, framing: adaptive}
  fill: blur
