# Deliberate pans and tilts: the L1-optimal path (Grundmann et al.) is made of still,
# constant-velocity and constant-acceleration segments, so a pan comes out as one steady sweep
# and a hold as a still frame. The horizon is held level (roll locked at frame 0's).
stages:
  smoother: {name: l1, max_crop: 0.1, horizon_lock: true}
  compensator: {name: warp, framing: adaptive}
  fill: blur
