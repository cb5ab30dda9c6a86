# How `reinead demo` judges the `tiny` run: a few steps of each attack on every held-out scene.

attacks:
  mim: {steps: 3}
  eot: {steps: 3, samples: 2}
  usp: {steps: 3, samples: 1, max_steps: 0, restarts: 1, selection_draws: 2}
seeds: 2                 # judge draws: 2 for tests (the demo: 10)
