# How `reinead demo` judges the `full` run (H = 8): longer attacks on every held-out scene.

attacks:
  mim: {steps: 100}
  eot: {steps: 100, samples: 8}
  usp: {steps: 100, samples: 4}
