"""The paired comparison of two attack reports: the sign test by hand, and `reinead compare` as a user runs it."""

import json

import pytest

from reinead.cli import main
from reinead.eval.paired import compare_reports, sign_test


def test_sign_test_against_hand_computation():
    # 0 of 5 discordant scenes on one side: 2 * (1/2)^5.
    assert sign_test(0, 5) == pytest.approx(2 / 32)
    # 1 against 4: 2 * (C(5,0) + C(5,1)) / 32 = 12 / 32.
    assert sign_test(4, 1) == pytest.approx(12 / 32)
    # An even split is no evidence at all, and neither is no discordant scene.
    assert sign_test(3, 3) == 1.0
    assert sign_test(0, 0) == 1.0
    # Session 22's split on 180 scenes, 11 against 25, read p = 0.029.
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
