# Handheld footage that may pan: every axis follows intended motion (constant velocity) while
# the Rauch-Tung-Striebel pass removes shake without lag. A window of at least 48 future frames
# keeps it to one pass (the same smoothing as the whole-clip pass on the tuning set, and faster
# end to end); the runner holds 59 frames. Uncovered borders keep the previous frame's
# content, as vid.stab does. `stabflow run` without a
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
    window: 48
    model_x: constant-velocity
    model_y: constant-velocity
    model_theta: constant-velocity
  compensator: {name: warp, border: keep}
  sink: {name: av, codec: libx264}
