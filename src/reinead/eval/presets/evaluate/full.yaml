# Every attack at the paper's settings (each attack class's defaults) on every held-out scene,
# with the full Rein-EAD run (H = 8) and longer baseline training.

run: full                # the run preset of that name (reinead/train/presets/full.yaml, without the demo's judging)
baselines:
  segmenter: {epochs: 12}
  segmenter_dagger: {epochs: 12, eot_steps: 50, eot_samples: 8}
  doa: {epochs: 5, views_per_instance: 6, pgd_alpha: 0.03137254901960784, pgd_steps: 30}  # alpha 8/255
  ead: {iterations: 500}   # as many episodes as the full run's online phase
attacks: {fgsm: {}, pgd: {}, mim: {}, eot: {}, eot2d: {}, uap: {}, sib: {}, genap: {}, transfer: {}, rgf: {},
          nattack: {}, usp: {}, perception: {}, policy: {}, full_pipeline: {}, full_pipeline_camera: {}}
test_limit: null
iterations: [10, 25, 50, 100]
