# The stillest output for any footage, at the cost of more crop: the L1-optimal camera path
# (Grundmann et al.) inside a 15 % crop window. Compare vid.stab's smoothing=30.
stages:
  smoother: {name: l1, max_crop: 0.15}
  compensator: {name: warp, framing: adaptive, border: blur}
