# reinead evaluate's default: 63 minutes on 2 cores from nothing (session 11; 15 of them training).
# Every defender against every attack at the quick budgets (`reinead.attacks.presets.QUICK`) on 36
# held-out scenes, with the demo's Rein-EAD run (`run: demo`, reused from reports/demo when it
# matches). Everything here is the
# default of `reinead.eval.evaluate_config.EvaluateConfig`; copy this file and edit it, then pass it
# with `--config FILE`.
