# Seconds to minutes on 2 cores: the tiny run, one or two steps of each attack, for tests.

run: tiny
baselines:
  segmenter: {epochs: 1, views_per_instance: 2}
  segmenter_dagger: {epochs: 1, views_per_instance: 2, eot_steps: 1, eot_samples: 1}
  doa: {epochs: 1, views_per_instance: 2, pgd_steps: 1, test_views: 1}
  ead: {iterations: 2, batch: 8}
attacks:
  mim: {steps: 2}
  eot: {steps: 2, samples: 1}
  transfer: {steps: 1, samples: 1, surrogate_epochs: 1}
  rgf: {queries: 13, samples: 3}
  usp: {steps: 1, samples: 1, max_steps: 0, restarts: 2, selection_draws: 2}
  policy: {steps: 1, samples: 2, max_steps: 0, restarts: 1, selection_draws: 2}
test_limit: 6
seeds: 2
patch_fractions: [0.2, 0.3]
patch_shapes: [rectangle, star]
iterations: [1, 2]
