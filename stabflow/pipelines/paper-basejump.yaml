# The paper's base jump as printed (section IV): its chain (pipelines/paper.yaml) with the
# desired motion from a causal Kalman filter on x and y positions and velocities, and none on
# θ (no rotation is wanted: the desired angle is 0). The filter runs forward only, each desired
# pose from the frames up to it (eqs 2-3), so it lags turns of the intended motion a little
# and can run live. q comes from strength (0.8 s: shake with a period under about 1.5 s removed),
# which the paper does not give.
analysis:
  width: 640
stages:
  features: {name: sift, grid: 0, nominal_trust: 1.0}
  clusterer: {name: fuzzy, k: 4, membership: one-minus, threshold: 0.5, trust_increment: 1.0}
  motion: {name: rigid, refine: false, scene_grid: 0, min_matches: 1, cut_fraction: 0.0}
  smoother: {name: kalman, mode: causal, model_x: constant-velocity,
             model_y: constant-velocity, model_theta: zero, strength: 0.8}
  compensator: {name: warp, framing: none, correction: printed}
  fill: black
