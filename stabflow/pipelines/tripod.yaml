# A camera meant to be still (the paper's fixed-camera videos; vid.stab's tripod=1): every frame
# is held at frame 0's view. Corrections then grow with the drift, so motion is measured on a
# 480 px proxy (the drift accumulates every frame's error) and the compensator zooms each frame
# by the least that hides its border, up to a 20 % crop, changing the zoom by at most 1 % a
# second so the shot stays locked off (two passes); anything beyond that is filled with a
# blurred edge.
analysis:
  width: 480
stages:
  smoother: {name: kalman, tripod: true}
  compensator: {name: warp, framing: adaptive, max_crop: 0.2, zoom_rate: 0.01}
  fill: blur
