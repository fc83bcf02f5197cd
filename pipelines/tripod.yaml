# A camera meant to be still (the paper's fixed-camera videos; vid.stab's tripod=1): every frame
# is held at frame 0's view. Corrections then grow with the drift, so the compensator finds the
# smallest static zoom that hides the border over the whole clip (two passes), up to a 20 % crop;
# anything beyond that is filled with a blurred edge.
stages:
  smoother: {name: kalman, tripod: true}
  compensator: {name: warp, framing: auto, max_crop: 0.2, border: blur}
