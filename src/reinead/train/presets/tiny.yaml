# Seconds on 2 cores: 4 classes, H = 2, a few iterations of everything. For tests and a first try.

world:
  classes: [mug, car, tree, house]
  train_instances: 4
  test_instances: 3
  patch_fraction: 0.4    # twice the paper's 20 %, so a tiny run's few attack steps break something
dynamics:
  horizon: 2
backbone:
  epochs: 6
  views_per_instance: 12
oapa:
  steps: 3
offline:
  iterations: 20
  batch: 16
online:
  iterations: 4
  batch: 16
