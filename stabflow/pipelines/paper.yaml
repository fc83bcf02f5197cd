# The paper as printed (Veon, Mahoor and Voyles, IROS 2011), a camera meant to be still: SIFT-ME
# features tracked with trust (new ones at 1, +1 for each that carries a global estimate),
# k-means then eq. (4) memberships (1 - d², the minus our copy lost as it lost eq. (7)'s; β in
# degrees, translations in pixels), the best cluster by eq. (5) with trust alone and its members
# by eq. (6); β clustered first, eq. (8) translations second, their means the estimate; the
# motion accumulated and a causal Kalman filter whose state model is zero with a very low Q; eq.
# (9) as printed; black borders, no zoom; no frame screened (one feature gives an estimate).
# Where the paper gives no value: k = 4, t = 0.5, SIFT on the frame at up to 640 px (its clips
# were 160x120 and 640x480), R a shake of 4 px and 1°.
analysis:
  width: 640
stages:
  features: {name: sift, grid: 0, nominal_trust: 1.0}
  clusterer: {name: fuzzy, k: 4, membership: one-minus, threshold: 0.5, trust_increment: 1.0}
  motion: {name: rigid, refine: false, scene_grid: 0, min_matches: 1, cut_fraction: 0.0}
  smoother: {name: kalman, mode: causal, model_x: zero-state, model_y: zero-state,
             model_theta: zero-state}
  compensator: {name: warp, framing: none, correction: printed}
  fill: black
