# Batch transcodes, when speed matters more than the last tenth of a pixel: corners
# tracked by Lucas-Kanade (klt) on a small proxy instead of SIFT, the camera's motion chosen by a
# robust fit on points (ransac: no orientations needed), the rigid model, and one pass: the
# Kalman smoother sees 48 future frames and keeps its corrections inside a fixed 10 % crop
# window, which the warp's fixed zoom hides (framing: window), so no frame shows a border; it
# shows less of the picture than the default, which zooms each frame by the least it needs.
# For live input (cameras, streams) the `live` preset waits for 12 future frames, not 59.
analysis:
  width: 320   # at 240 px, 200 corners: path errors up to 1.8x the default's on panning clips
stages:
  features: {name: klt, max_features: 400, window: 11, levels: 2}
  clusterer: ransac
  motion: rigid
  smoother: {name: kalman, mode: rts, window: 48, strength: 0.8, max_crop: 0.1}
  compensator: {name: warp, framing: window}
  fill: blur
