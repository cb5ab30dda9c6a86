# The run of `reinead demo` (how the demo judges it: reinead/eval/presets/demo/demo.yaml).
# The settings below are what it changes in the defaults of each section of
# `reinead.train.run_config.RunConfig`; copy this file, edit it and pass it with
# `--config FILE` (it is read on top of the preset given by --preset).

world:
  shades: 3              # 36 classes: 12 objects in 3 shades
  train_instances: 20    # 720 training scenes
  test_instances: 5      # 180 held-out scenes
  patch_fraction: 0.2    # the paper's 20 % of the front-view box
backbone:
  epochs: 6
online:
  # Beyond the paper: every 20 rounds, re-make 128 bank patches by USP against the current
  # defender. With the OAPA bank alone the perception model soon solves every training episode
  # at its first view and the policy learns little (USP ASR 37.3 % against 26.5 % with the
  # refresh, uniform random actions of the same perception model 29.7 %).
  # `--set online.refresh_every=0` is the paper's recipe.
  refresh_every: 20
