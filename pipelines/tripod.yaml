# The paper's fixed-camera videos: the desired motion is always zero on every axis, so the
# picture is held still (state model of zeros, eq. 2 with A = 0).
stages:
  smoother:
    name: kalman
    model_x: zero
    model_y: zero
    model_theta: zero
  compensator: {name: warp, border: black}
