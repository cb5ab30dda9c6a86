# How `reinead demo` judges the `demo` run (reinead/train/presets/demo.yaml): about 24 minutes on
# 2 cores in all, two settings of 72 held-out scenes each. A demo preset is an evaluate config
# (`reinead.eval.evaluate_config.EvaluateConfig`) on top of `reinead.eval.demo.demo_defaults`; a
# demo config file (`--config`) may hold the run's sections beside these fields or under `run`.

test_limit: 72           # 2 of the 5 test instances of each of the 36 classes
further_geometries: [visible]   # also trained (on the same backbone and bank) and judged where the patch stays in sight
