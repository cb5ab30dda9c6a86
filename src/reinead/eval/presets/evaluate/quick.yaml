# reinead evaluate's default: on 2 cores from nothing 18 min 46 s on a fast machine, 41 min 14 s
# on one about 3.5 times slower, under the evaluation protocol (ten judge draws, the adaptive
# attacks' K = 4 draws), with the paper's rein_ead judged once (docs/results.md, robustness):
# 17 defenders against 14 attacks at the quick budgets (`reinead.attacks.presets.QUICK`) on 36
# held-out scenes, with the demo's Rein-EAD run (`run: demo`, reused from reports/demo when it
# matches). The rest is the default of `reinead.eval.evaluate_config.EvaluateConfig`; copy this
# file and edit it, then pass it with `--config FILE`.

# Left to the standard preset (and the demo), to spare this one's time on 2 cores: the
# sided variant beyond the paper (rein_ead_sided and its control rein_ead_sided_random, which the
# demo measures on every seed), and the query attacks RGF and NAttack (409 s at 100 queries):
# USP's ASR was at least theirs on every defender in the quick runs that had them, and without
# them no defender's worst case changes, scene by scene.
defenders: [undefended, random_movement, jpeg, lgs, pad, sac, sac_dagger, pz, pz_dagger, doa, ead,
            rein_ead_single_view, rein_ead_random, rein_ead_sweep, rein_ead_sided_sweep, rein_ead_tour, rein_ead]
attacks: [fgsm, pgd, mim, eot, eot2d, uap, sib, genap, transfer, usp, perception, policy, full_pipeline,
          full_pipeline_camera]
