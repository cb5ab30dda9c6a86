"""The evaluation grid: shared and per-defender attacks, and the adaptive worst case."""

import json

import pytest
import torch

from reinead.defenses.base import Undefended
from reinead.env import OrbitDynamics
from reinead.eval.detection import DetectionResult
from reinead.eval.evaluate import ADAPTIVE_WORST, DefenderResult, attack_success_rate, evaluate, held_out_scenes
from reinead.eval.tasks import task_table


@pytest.fixture(scope="module")
def undefended(small_world, small_backbone):
    task, backbone = small_backbone
    return Undefended(small_world, backbone, task, OrbitDynamics())


def test_attack_success_rate_by_hand():
    clean = torch.tensor([True, True, True, False])
    attacked = torch.tensor([False, True, False, False])
    assert attack_success_rate(clean, attacked) == 2 / 3
    assert attack_success_rate(torch.zeros(3, dtype=torch.bool), attacked[:3]) == 0.0


def test_adaptive_worst_is_the_union_of_the_adaptive_attacks(small_world, undefended):
    data = held_out_scenes(small_world, OrbitDynamics(), seed=1)
    attacks = {"mim": {"steps": 3}, "usp": {"steps": 3, "samples": 1}, "policy": {"steps": 3}}
    results = evaluate(small_world, [undefended], attacks, data, log=lambda line: None)
    asr = results["undefended"].asr
    assert set(asr) == {"mim", "usp", "policy", ADAPTIVE_WORST}
    assert max(asr["usp"], asr["policy"]) <= asr[ADAPTIVE_WORST] <= asr["usp"] + asr["policy"]
    assert results["undefended"].attack_cost["usp"]["iterations"] == 3


def test_a_stopped_grid_resumes_with_the_cells_it_had_not_finished(small_world, undefended, tmp_path):
    from reinead.defenses.random_movement import RandomMovement

    moving = RandomMovement(small_world, undefended.backbone, undefended.task, OrbitDynamics(horizon=2), 2)
    data = held_out_scenes(small_world, OrbitDynamics(), seed=1)
    attacks = {"fgsm": {}, "usp": {"steps": 2, "samples": 1}}
    first_lines = []
    first = evaluate(small_world, [undefended, moving], {"fgsm": {}}, data, log=first_lines.append, seeds=3,
                     folder=tmp_path)
    assert len(first_lines) == 1  # fgsm once, shared by both defenders
    assert len(first["random_movement"].attacked_accuracy_per_step["fgsm"]) == 3  # steps 0..2
    lines = []
    again = evaluate(small_world, [undefended, moving], attacks, data, log=lines.append, seeds=3, folder=tmp_path)
    assert len(lines) == 2 and all("usp" in line for line in lines)  # only the new cells ran
    assert again["undefended"].asr["fgsm"] == first["undefended"].asr["fgsm"]
    cells = (tmp_path / "cells.jsonl").read_text().splitlines()
    assert len(cells) == 2 + 2 + 2  # clean, fgsm, usp for each defender
    assert len(json.loads(cells[1])["correct"]) == 3  # the random mover, judged with three seeds


def test_each_task_has_its_table_of_a_block():
    asr = DefenderResult(0.9, [0.9], asr={"eot": 0.25})
    assert "| undefended | 90.0 | 25.0 |" in task_table("classification", {"undefended": asr}, {})
    ap = DetectionResult(0.5, ap={"eot": 0.125})
    assert "| undefended | 50.0 | 12.5 |" in task_table("detection", {"undefended": ap}, {})
    halves = {"Impersonation": "table one", "Dodging": "table two"}
    assert task_table("verification", {}, halves) == "Impersonation\n\ntable one\nDodging\n\ntable two"
