# Full-frame: the whole picture, with more of the shake removed than the border-free presets
# can (their zoom budget caps how far a correction may go). The default chain with a stronger
# smoother (shake with a period under about 2.4 s removed, as smooth does) whose corrections
# stay inside a crop window chosen over time from what vid.stab's smoothing=30 would need here
# (auto_crop: a Gaussian of σ 0.35 s), up to 25 %; nothing is zoomed: what a frame does not
# cover is taken from the frames around it, within a second each way, each warped by its own
# camera pose (fill: mosaic), and blurred where none shows it. Its frames are held in memory
# (256 MiB of pictures at most); close objects with strong parallax can show a patchy edge.
analysis:
  memory: 256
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
    strength: 1.25
    ends: forecast
    max_crop: 0.25
    auto_crop: 0.35
  compensator: {name: warp, framing: none}
  fill: mosaic
  sink: {name: av, codec: libx264}
