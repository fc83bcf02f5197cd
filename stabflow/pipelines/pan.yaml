# Deliberate pans and tilts: the L1-optimal path (Grundmann et al.) is made of still,
# constant-velocity and constant-acceleration segments, so a pan comes out as one steady sweep
# and a hold as a still frame. The horizon is held level (roll locked at frame 0's). The crop
# window is chosen over time from what the shake needs (auto_crop), up to 15 %.
stages:
  smoother: {name: l1, max_crop: 0.15, auto_crop: 0.25, horizon_lock: true}
  compensator: {name: warp, framing: adaptive}
  fill: blur
