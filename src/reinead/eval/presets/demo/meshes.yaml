# How `reinead demo` judges the `meshes` run (reinead/train/presets/meshes.yaml) on the 59
# held-out meshes: the paper's Rein-EAD with the controls of its policy that the time of a
# pretrained backbone on 2 cores allows, against the demo's attacks and the full pipeline.
# The sided variant and the sweeps are left to the procedural world's demo.

defenders: [undefended, random_movement, rein_ead_random, rein_ead]
attacks:
  mim: {steps: 50}
  eot: {steps: 100, samples: 4}
  # The adaptive attacks at a cut of the protocol's budget (docs/protocol.md) to fit 2 cores: 30
  # to 60 iterations, one climb, K = M = 2 draws, 8 selection draws.
  usp: {steps: 30, samples: 2, max_steps: 60, restarts: 1, selection_draws: 8}
  full_pipeline: {steps: 30, samples: 2, max_steps: 60, restarts: 1, selection_draws: 8}
