# How `reinead demo` judges the `demo` run (reinead/train/presets/demo.yaml): about 20 minutes on
# 2 cores in all, two settings of 72 held-out scenes each. A demo config file (`--config`) holds
# these fields and the run's sections side by side; the fields are `reinead.eval.demo.DemoConfig`'s.

test_limit: 72           # 2 of the 5 test instances of each of the 36 classes
further_geometries: [visible]   # also trained and judged where the patch stays in sight
