# The training budgets of the paper's object classification table on the demo's world.

world:
  shades: 3
  train_instances: 20
  test_instances: 5
backbone:
  epochs: 6
offline:
  iterations: 563        # 100 epochs of the 720 training scenes at batch 128
  batch: 128
  lr: 2.0e-4
online:
  iterations: 1172       # 150,000 episodes in rounds of 128
  batch: 128
  lr: 1.0e-4             # the paper's one rate for every part
  policy_lr: 1.0e-4
  minibatches: 1         # n = 2 updates of one step each
  # gamma 0.95 and r_patch 0.8 are the defaults; no bank refresh (the paper's recipe)
