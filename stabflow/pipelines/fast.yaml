# Batch transcodes, when speed matters more than the last tenth of a pixel: corners
# tracked by Lucas-Kanade (klt) on a small proxy instead of SIFT, the camera's motion chosen by a
# robust fit on points (ransac: no orientations needed), the rigid model. The Kalman smoother
# sees 48 future frames and keeps its corrections inside a 10 % crop window; the warp zooms each
# frame by the least it needs up to 3 %, at most 5 % a second, looking 19 frames ahead, and what
# its corrections uncover beyond that shows the previous output frame (keep, as vid.stab's
# crop=keep; never across a scene cut): at least 0.9 of the picture is kept where the default's
# zoom keeps 0.82 on strong shake. One pass (each frame decoded once) where analysis.memory holds
# the frames it looks ahead (78 at 30 fps: up to 854x480 at 128 MiB), else two. For live input
# (cameras, streams) the `live` preset waits for 11 frames.
analysis:
  width: 320   # at 240 px, 200 corners: path errors up to 1.8x the default's on panning clips
  memory: 128  # one pass up to 854x480
stages:
  features: {name: klt, max_features: 400, window: 11, levels: 2}
  clusterer: ransac
  motion: rigid
  smoother: {name: kalman, mode: rts, window: 48, strength: 0.8, max_crop: 0.1}
  compensator: {name: warp, framing: adaptive, max_crop: 0.03}
  fill: keep
