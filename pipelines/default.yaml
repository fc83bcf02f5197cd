# Handheld footage that may pan: every axis follows intended motion (constant velocity) while
# the Rauch-Tung-Striebel pass removes shake without lag. A 30-frame window keeps it to one
# pass (within 0.13 px of the whole-clip pass, measured faster end to end). `stabflow run`
# without a pipeline uses this chain.
analysis:
  width: 320   # SIFT doubles its input internally: 320 costs what 640 would, and measured best
stages:
  source: av
  features: sift
  clusterer: fuzzy
  motion: rigid
  smoother:
    name: kalman
    mode: rts
    window: 30
    model_x: constant-velocity
    model_y: constant-velocity
    model_theta: constant-velocity
  compensator: warp
  sink: {name: av, codec: libx264}
