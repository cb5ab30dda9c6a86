# reinead evaluate's default: every defender but the mean-policy control against every attack at the
# quick budgets (`reinead.attacks.presets.QUICK`) on 36 held-out scenes, with the demo's Rein-EAD run
# (`run: demo`, reused from reports/demo when it matches). The rest is the default of
# `reinead.eval.evaluate_config.EvaluateConfig`; copy this file and edit it, then pass it with
# `--config FILE`.

# rein_ead_mean (the learned policy's mean actions) is left to the demo and the standard preset: the
# demo measures it on every seed, and its 4 minutes here help keep the preset near its 30.
defenders: [undefended, random_movement, jpeg, lgs, pad, sac, sac_dagger, pz, pz_dagger, doa, ead,
            rein_ead_single_view, rein_ead_random, rein_ead_sweep, rein_ead]
