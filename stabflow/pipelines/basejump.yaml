# The paper's base-jump setup: x and y positions and velocities follow the intended motion,
# no rotation is wanted (θ uses the zero model).
# mode: causal is the paper's filter: a Kalman filter runs forward only, each desired pose from
# the frames up to it (eqs 2-3), so it lags turns of the intended motion a little and can run
# live. For the Rauch-Tung-Striebel variant (a backward pass too: no lag) set mode: rts, with
# window: 48 to keep it to one pass as pipelines/default.yaml does, or on the command line
# `--set smoother.mode=rts`.
stages:
  smoother:
    name: kalman
    mode: causal
    model_x: constant-velocity
    model_y: constant-velocity
    model_theta: zero
