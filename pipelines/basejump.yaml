# The paper's base-jump setup: x and y positions and velocities follow the intended motion,
# no rotation is wanted (θ uses the zero model).
stages:
  smoother:
    name: kalman
    model_x: constant-velocity
    model_y: constant-velocity
    model_theta: zero
