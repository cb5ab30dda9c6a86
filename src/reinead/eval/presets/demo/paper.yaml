# How `reinead demo` judges the `paper` run.

attacks:
  # 200 iterations, the paper's 100 doubled so that the reported figures come from attacks that
  # stopped rising. The paper's M = 128 views per EoT step is cut to 8 and USP's trajectories
  # to 4 (CPU time).
  mim: {steps: 200}
  eot: {steps: 200, samples: 8}
  usp: {steps: 200, samples: 4}
test_limit: 144
