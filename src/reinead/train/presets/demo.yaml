# The run of `reinead demo` (how the demo judges it: reinead/eval/presets/demo/demo.yaml).
# The settings below are what it changes in the defaults of each section of
# `reinead.train.run_config.RunConfig`; copy this file, edit it and pass it with
# `--config FILE` (it is read on top of the preset given by --preset).
# Its Rein-EAD is the paper's: the Gaussian policy pi(b_t) reading the belief, the OAPA bank with
# no refresh, the mean actions at test; the budgets are cut to fit 2 cores (the `paper` preset
# has the paper's), and the two online settings below make up for the cut. The demo also trains
# and judges the sided variant beyond the paper (`reinead.train.sided`), which takes these too.

world:
  shades: 3              # 36 classes: 12 objects in 3 shades
  train_instances: 20    # 720 training scenes
  test_instances: 5      # 180 held-out scenes
backbone:
  epochs: 6
online:
  # Beyond the paper's one rate (1e-4, the `paper` preset), for the cut budget: the action and
  # value heads learn at 1e-3. At 3e-4 PPO hardly moved the sided policy in the demo's 6,400
  # episodes (approximate KL 0.0006 a round, no clip); at 1e-3 (KL 0.003 to 0.005) it leads
  # uniform random actions of its own perception model by 10.5, 12.2 and 14.1 points on three
  # training seeds of four and trails them by 5.6 on the fourth, under the four adaptive attacks at
  # 200 iterations (docs/results.md, the policy's contribution); 3e-3 turned seed 1's policy into
  # a sweep the full pipeline follows.
  policy_lr: 1.0e-3
  # Beyond the paper's n = 2 passes a round, each with J_percep, for the cut budget: four passes,
  # the last two for the action and value heads alone. Against two, on five training runs of the
  # sided policy (the demo's stages under USP; seeds 0 to 3 of the quick benchmark's scenes under
  # the four adaptive attacks at 200 iterations), the policy's own worst case fell by 7.5 to 11.4
  # points on four and rose by 5.8 on seed 2, whose policy the full pipeline followed to the
  # edge; over the seeds its mean is 27.3 (33.8) and the mean lead over uniform actions of its
  # perception model 10.1 (7.8). Clean accuracy moved by 0.0 to -2.7 (docs/results.md, the
  # policy's contribution). Four passes that each take J_percep weakened uniform actions instead.
  # `--set online.updates=2 --set online.perception_updates=null` is the paper's.
  updates: 4
  perception_updates: 2
