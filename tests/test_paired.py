"""The paired comparison of two attack reports, or of two defenders of one evaluation: the sign test by hand,
and `reinead compare` as a user runs it."""

import json

import pytest

from reinead.cli import main
from reinead.eval.paired import compare_defenders, compare_reports, sign_test


def test_sign_test_against_hand_computation():
    # 0 of 5 discordant scenes on one side: 2 * (1/2)^5.
    assert sign_test(0, 5) == pytest.approx(2 / 32)
    # 1 against 4: 2 * (C(5,0) + C(5,1)) / 32 = 12 / 32.
    assert sign_test(4, 1) == pytest.approx(12 / 32)
    # An even split is no evidence at all, and neither is no discordant scene.
    assert sign_test(3, 3) == 1.0
    assert sign_test(0, 0) == 1.0
    # A split measured on 180 scenes, 11 against 25, read p = 0.029.
    assert sign_test(11, 25) == pytest.approx(0.029, abs=0.0005)


def _report(defense: str, outcomes: list[tuple[bool, bool]], names: list[str] | None = None) -> dict:
    """An attack report of (clean_correct, success) per scene."""
    names = names or [f"scene/{i}" for i in range(len(outcomes))]
    return {"attack": "usp", "defense": defense, "scenes": [
        {"scene": name, "clean_correct": clean, "success": broken, "attacked_correct": clean and not broken}
        for name, (clean, broken) in zip(names, outcomes, strict=True)]}


def test_compare_counts_the_scenes_each_side_breaks_alone():
    # Scenes: broken under both, under A only, under B only (three), clean-wrong under A.
    a = _report("learned", [(True, True), (True, True), (True, False), (True, False), (True, False), (False, False)])
    b = _report("uniform", [(True, True), (True, False), (True, True), (True, True), (True, True), (True, False)])
    comparison = compare_reports(a, b)
    assert (comparison.broken_both, comparison.broken_a_only, comparison.broken_b_only) == (1, 1, 3)
    assert comparison.a.asr == pytest.approx(2 / 5) and comparison.b.asr == pytest.approx(4 / 6)
    assert comparison.p_value == pytest.approx(sign_test(1, 3))


def test_reinead_compare_prints_and_refuses_other_scenes(tmp_path, capsys):
    a, b, other = tmp_path / "a", tmp_path / "b.json", tmp_path / "other"
    a.mkdir()
    other.mkdir()
    outcomes = [(True, False)] * 6 + [(True, True)] * 2
    (a / "results.json").write_text(json.dumps(_report("rein_ead", outcomes)))
    b.write_text(json.dumps(_report("rein_ead_random", [(True, True)] * 8)))
    assert main(["compare", str(a), str(b), "--json"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert "under A only 0, under B only 6" in lines[-2]
    figures = json.loads(lines[-1])
    assert figures["scenes"] == 8 and figures["p_value"] == pytest.approx(2 / 64)
    (other / "results.json").write_text(json.dumps(_report("x", outcomes, [f"elsewhere/{i}" for i in range(8)])))
    assert main(["compare", str(a), str(other)]) == 2
    assert "judged different scenes" in capsys.readouterr().err
    assert main(["compare", str(a), str(tmp_path / "missing")]) == 2
    assert "holds no attack report" in capsys.readouterr().err
    (other / "results.json").write_text(json.dumps({"scenes": [{"scene": "scene/0"}]}))
    assert main(["compare", str(a), str(other)]) == 2
    assert "every scene needs scene, clean_correct, success" in capsys.readouterr().err
    (other / "results.json").write_text(json.dumps(_report("x", outcomes[:2], ["scene/0", "scene/0"])))
    assert main(["compare", str(a), str(other)]) == 2
    assert "names a scene twice" in capsys.readouterr().err


def _evaluation(folder, cells: dict[tuple[str, str], list[list[bool]]]) -> None:
    """An evaluation report of the given cells (per seed, per scene: the final answer is right)."""
    (folder / "grid").mkdir(parents=True)
    attacks = sorted({attack for _, attack in cells if attack != "clean"})
    (folder / "config.json").write_text(json.dumps({"attacks": {a: {} for a in attacks},
                                                    "run": {"task": "classification"}}))
    lines = [json.dumps({"defense": d, "attack": a, "correct": c, "accuracy_per_step": [[0.0]] * len(c),
                         "objective": [], "cost": {}}) for (d, a), c in cells.items()]
    (folder / "grid" / "cells.jsonl").write_text("\n".join(lines) + "\n")


def test_compare_defenders_of_an_evaluation_by_their_share_of_seeds_broken(tmp_path, capsys):
    # Four scenes. "learned" is judged on two seeds: USP breaks scene 0 on seed 0 and the policy
    # attack scene 1 on seed 1, FGSM scene 2 on seed 0; scene 3 is wrong clean. "uniform", one
    # seed: USP breaks scenes 0, 1 and 3, the policy attack scene 0 again, FGSM nothing.
    T, F = True, False
    _evaluation(tmp_path, {
        ("learned", "clean"): [[T, T, T, F], [T, T, T, F]], ("learned", "usp"): [[F, T, T, F], [T, T, T, F]],
        ("learned", "policy"): [[T, T, T, F], [T, F, T, F]], ("learned", "fgsm"): [[T, T, F, F], [T, T, T, F]],
        ("uniform", "clean"): [[T, T, T, T]], ("uniform", "usp"): [[F, F, T, F]],
        ("uniform", "policy"): [[F, T, T, T]], ("uniform", "fgsm"): [[T, T, T, T]]})
    adaptive = compare_defenders(tmp_path, "learned", "uniform")
    # Adaptive shares: learned 1/2, 1/2, 0, 0; uniform 1, 1, 0, 1: three scenes for uniform, one tie.
    assert (adaptive.broken_both, adaptive.broken_a_only, adaptive.broken_b_only) == (0, 0, 3)
    assert adaptive.p_value == pytest.approx(2 / 8)
    assert adaptive.a.asr == pytest.approx(1 / 3) and adaptive.b.asr == pytest.approx(3 / 4)
    assert (adaptive.a.broken, adaptive.a.clean_correct) == (1.0, 3.0)
    # Over every attack FGSM's scene 2 counts for the learned side: 1 against 3.
    worst = compare_defenders(tmp_path, "learned", "uniform", "worst_case")
    assert (worst.broken_a_only, worst.broken_b_only) == (1, 3) and worst.p_value == pytest.approx(10 / 16)
    assert worst.a.asr == pytest.approx(1 / 2)
    assert compare_defenders(tmp_path, "learned", "uniform", "fgsm").broken_a_only == 1
    assert main(["compare", str(tmp_path), "--defenders", "learned", "uniform", "--json"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert "under A only 0, under B only 3" in lines[-2] and json.loads(lines[-1])["p_value"] == pytest.approx(0.25)
    for args, message in [(["--defenders", "learned", "nobody"], "no defender 'nobody': it judged learned, uniform"),
                          (["--defenders", "learned", "uniform", "--column", "eot"], "has no column 'eot'"),
                          ([], "two attack reports, or evaluation reports with --defenders"),
                          ([str(tmp_path), "--column", "usp"], "it needs --defenders A B")]:
        assert main(["compare", str(tmp_path), *args]) == 2
        assert message in capsys.readouterr().err
    assert main(["compare", str(tmp_path / "grid"), "--defenders", "learned", "uniform"]) == 2
    assert "holds no evaluation report" in capsys.readouterr().err


def test_compare_pools_training_runs_scene_by_scene_and_reports_each_run(tmp_path, capsys):
    """Two training runs of the same four held-out scenes: each scene of each run is a unit of the
    sign test, the ASRs are pooled counts, and each run's own figures are printed beside."""
    T, F = True, False
    first, second = tmp_path / "seed0", tmp_path / "seed1"
    _evaluation(first, {("learned", "clean"): [[T, T, T, T]], ("learned", "usp"): [[F, T, T, T]],
                        ("uniform", "clean"): [[T, T, T, T]], ("uniform", "usp"): [[F, F, F, T]]})
    _evaluation(second, {("learned", "clean"): [[T, T, T, F]], ("learned", "usp"): [[F, F, T, F]],
                         ("uniform", "clean"): [[T, T, T, T]], ("uniform", "usp"): [[T, F, T, T]]})
    pooled = compare_defenders([first, second], "learned", "uniform", "usp")
    # Run 0: learned breaks scene 0, uniform 0, 1, 2. Run 1: learned 0, 1; uniform 1.
    assert pooled.scenes == 8 and (pooled.broken_both, pooled.broken_a_only, pooled.broken_b_only) == (2, 1, 2)
    assert pooled.p_value == pytest.approx(sign_test(1, 2))
    assert pooled.a.asr == pytest.approx(3 / 7) and pooled.b.asr == pytest.approx(4 / 8)
    assert [(run.asr_a, run.asr_b) for run in pooled.runs] == [(0.25, 0.75), (pytest.approx(2 / 3), 0.25)]
    assert main(["compare", str(first), str(second), "--defenders", "learned", "uniform", "--column", "usp"]) == 0
    out = capsys.readouterr().out
    assert "8 scenes pooled over 2 training runs" in out and "B minus A by run: +50.0, -41.7 points" in out
    short = tmp_path / "short"
    _evaluation(short, {("learned", "clean"): [[T, T]], ("learned", "usp"): [[F, T]],
                        ("uniform", "clean"): [[T, T]], ("uniform", "usp"): [[F, F]]})
    assert main(["compare", str(first), str(short), "--defenders", "learned", "uniform"]) == 2
    assert "judged different numbers of scenes (2, 4)" in capsys.readouterr().err


def _results(folder, defenders: dict[str, tuple[float, dict[str, float], dict[str, float]]],
             view_average: dict[str, float] | None = None) -> None:
    """A report's results.json: per defender its clean accuracy, ASR by column, worst-draw ASR
    (and the softmax average of its views, None where not kept)."""
    folder.mkdir(parents=True)
    (folder / "results.json").write_text(json.dumps({"defenders": {
        name: {"clean_accuracy": clean, "asr": asr, "asr_any_draw": worst,
               "view_average_accuracy": (view_average or {}).get(name)}
        for name, (clean, asr, worst) in defenders.items()}}))


def test_pool_gives_each_figures_mean_spread_and_range_across_training_runs(tmp_path, capsys):
    for seed, (lead, worst) in enumerate([(0.1, 0.3), (0.3, 0.5), (0.2, 0.4)]):
        _results(tmp_path / f"seed{seed}", {
            "undefended": (0.9, {"usp": 1.0, "adaptive_worst": 1.0}, {}),
            "rein_ead": (0.95, {"usp": lead, "adaptive_worst": lead + 0.05}, {"adaptive_worst": worst})},
                 {"rein_ead": 0.96 + seed / 100})
    reports = [str(tmp_path / f"seed{seed}") for seed in range(3)]
    assert main(["pool", *reports, "--out", str(tmp_path / "pooled.md")]) == 0
    out = capsys.readouterr().out
    assert "over 3 training runs" in out
    assert ("| defender | clean | clean, softmax average of its views | usp | adaptive_worst | "
            "adaptive_worst, worst draw |") in out
    assert "| rein_ead | 95.0 ± 0.0 [95.0, 95.0] | 97.0 ± 1.0 [96.0, 98.0] | 20.0 ± 10.0 [10.0, 30.0] | " \
           "25.0 ± 10.0 [15.0, 35.0] | 40.0 ± 10.0 [30.0, 50.0] |" in out
    assert "| undefended | 90.0 ± 0.0 [90.0, 90.0] |  | 100.0 ± 0.0 [100.0, 100.0] | 100.0 ± 0.0 [100.0, 100.0] |  |" \
        in out  # no view average (a single view), no worst draw (judged once)
    assert (tmp_path / "pooled.md").read_text() == out
    assert main(["pool", reports[0]]) == 2 and "at least two training runs" in capsys.readouterr().err
    assert main(["pool", reports[0], str(tmp_path / "nothing")]) == 2
    assert "holds no evaluation report" in capsys.readouterr().err
