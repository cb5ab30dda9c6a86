# How `reinead demo` judges the `demo` run (reinead/train/presets/demo.yaml) on 72 held-out
# scenes of the paper's classification region. A demo preset is an evaluate config
# (`reinead.eval.evaluate_config.EvaluateConfig`) on top of `reinead.eval.demo.demo_defaults`; a
# demo config file (`--config`) may hold the run's sections beside these fields or under `run`.

test_limit: 72           # 2 of the 5 test instances of each of the 36 classes
# The paper's Rein-EAD with the controls of its policy, then the sided variant beyond the paper
# (`reinead.train.sided`, trained on the same backbone, bank and offline phase) with uniform
# actions of its own perception model. `--set 'further_geometries=["visible"]'` also trains and
# judges both in the visible region, where the patch stays in sight (docs/results.md).
defenders: [undefended, random_movement, rein_ead_single_view, rein_ead_random, rein_ead_sweep,
            rein_ead_sided_sweep, rein_ead_tour, rein_ead, rein_ead_sided_random, rein_ead_sided]
