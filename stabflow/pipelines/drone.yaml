# Drone, gimbal or vehicle footage: slow, smooth intended motion (including banking, which is
# kept) with fine vibration on top. A 1 s Gaussian average removes the vibration; corrections stay
# inside a crop window chosen over time from what the vibration needs (auto_crop), up to 15 %.
stages:
  smoother: {name: gaussian, strength: 1.0, max_crop: 0.15, auto_crop: 0.25}
  compensator: {name: warp, framing: adaptive}
  fill: blur
