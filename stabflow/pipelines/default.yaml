# Handheld footage that may pan: the paper's chain (SIFT-ME features, fuzzy clustering, the
# rigid model, a Kalman filter on the accumulated motion, the warp), border-free. Every axis
# follows intended motion (constant velocity) while the Rauch-Tung-Striebel pass removes shake
# with a period under about 1.5 s, without lag, over a window of at least 48 future frames (its
# memory stays bounded); past the clip's first and last frames the path goes on as its own
# motion forecasts it where that motion has kept a steady course (a sway), else straight.
# Corrections stay inside a crop window chosen over time (auto_crop: from what this passage's
# fast shake needs, up to 10 %), pulled toward the measured path where they would leave it;
# the warp zooms each frame by the least it needs, changing the zoom by at most 5 % a second so
# it is not seen breathing (it analyses the clip first): no frame shows a border, and calm
# passages keep more of the picture.
# `stabflow run` without a pipeline uses this chain.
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
    strength: 0.8
    ends: forecast
    max_crop: 0.1
    auto_crop: 0.12   # σ in s of vid.stab's default smoothing (10 frames each side at 30 fps)
  compensator: {name: warp, framing: adaptive}
  fill: blur
  sink: {name: av, codec: libx264}
