# The paper's fixed-camera videos: the desired motion is always zero on every axis, so the
# picture is held still (state model of zeros, eq. 2 with A = 0). Uncovered borders keep the
# previous frame's content (vid.stab's crop=keep), so the still picture stays still to its edge.
stages:
  smoother:
    name: kalman
    model_x: zero
    model_y: zero
    model_theta: zero
  compensator: {name: warp, border: keep}
