# Handheld footage that may pan: every axis follows intended motion (constant velocity) while
# the Rauch-Tung-Striebel pass removes shake without lag. A 60-frame window keeps it to one
# pass (the same smoothing as the whole-clip pass, measured faster end to end). Uncovered
# borders keep the previous frame's content, as vid.stab does. `stabflow run` without a
# pipeline uses this chain.
analysis:
  width: 240   # SIFT doubles its input internally; 240 measured as accurate as 320, and faster
stages:
  source: av
  features: sift
  clusterer: fuzzy
  motion: rigid
  smoother:
    name: kalman
    mode: rts
    window: 60
    model_x: constant-velocity
    model_y: constant-velocity
    model_theta: constant-velocity
  compensator: {name: warp, border: keep}
  sink: {name: av, codec: libx264}
