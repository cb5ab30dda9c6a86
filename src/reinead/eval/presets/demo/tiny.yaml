# How `reinead demo` judges the `tiny` run: a few steps of each attack on every held-out scene.

attacks:
  mim: {steps: 3}
  eot: {steps: 3, samples: 2}
  usp: {steps: 3, samples: 1}
