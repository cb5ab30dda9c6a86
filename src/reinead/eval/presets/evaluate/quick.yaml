# reinead evaluate's default: about 30 minutes on 2 cores. Every defender against every attack at
# the quick budgets (`reinead.attacks.presets.QUICK`) on 36 held-out scenes, with the demo's
# Rein-EAD run (`run: demo`, reused from reports/demo when it matches). Everything here is the
# default of `reinead.eval.evaluation.EvaluateConfig`; copy this file and edit it, then pass it
# with `--config FILE`.
