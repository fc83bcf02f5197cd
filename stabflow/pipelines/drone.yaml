# Drone, gimbal or vehicle footage: slow, smooth intended motion (including banking, which is
# kept) with fine vibration on top. A 1 s Gaussian average removes the vibration; corrections stay
# inside an 8 % crop window.
stages:
  smoother: {name: gaussian, strength: 1.0, max_crop: 0.08}
  compensator: {name: warp, framing: adaptive}
  fill: blur
