# The stillest output for any footage, at the cost of more crop: the default chain's Kalman
# smoother removing shake with a period under about 2.4 s, inside a crop window chosen over time
# from what vid.stab's smoothing=30 would need here (auto_crop: a Gaussian of σ 0.35 s), up to
# 25 %, so calm passages keep more of the picture. Compare vid.stab's smoothing=30.
stages:
  smoother: {name: kalman, mode: rts, window: 48, strength: 1.25, max_crop: 0.25, auto_crop: 0.35}
  compensator: {name: warp, framing: adaptive}
  fill: blur
