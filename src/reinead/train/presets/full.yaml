# The longer horizon (H = 8) and longer training, on the default world (12 classes).

dynamics:
  horizon: 8
backbone:
  epochs: 15
  views_per_instance: 8
oapa:
  patches_per_instance: 2
offline:
  iterations: 600
online:
  iterations: 500
