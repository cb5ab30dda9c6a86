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


def test_every_threat_breaks_the_trained_run_and_the_worst_case_is_the_union(trained_run, tmp_path):
    """On the trained run, one attack of each threat reaches an ASR above zero (white box and
    transfer on the undefended backbone, query and adaptive on Rein-EAD as well), and
    `adaptive_worst` is exactly the scenes that either adaptive attack broke, counted from the
    cells by hand."""
    trained, defenses = trained_run
    data = held_out_scenes(trained.world, defenses["rein_ead"].dynamics, seed=1)
    attacks = {"pgd": {"steps": 5}, "transfer": {"steps": 5, "samples": 2, "surrogate_epochs": 10},
               "rgf": {"queries": 61, "samples": 5, "alpha": 0.05}, "usp": {"steps": 5, "samples": 1},
               "policy": {"steps": 5}}
    chosen = [defenses["undefended"], defenses["rein_ead"]]
    results = evaluate(trained.world, chosen, attacks, data, log=lambda line: None, folder=tmp_path)
    undefended, rein_ead = results["undefended"].asr, results["rein_ead"].asr
    assert undefended["pgd"] > 0 and undefended["transfer"] > 0 and undefended["rgf"] > 0
    assert rein_ead["rgf"] > 0 and max(rein_ead["usp"], rein_ead["policy"]) > 0
    assert undefended["pgd"] > rein_ead["pgd"]  # the transferred white-box patch hurts the mover less
    cells = {(c["defense"], c["attack"]): torch.tensor(c["correct"][0])
             for c in map(json.loads, (tmp_path / "cells.jsonl").read_text().splitlines())}
    for name, asr in results.items():
        clean = cells[name, "clean"]
        broken = clean & (~cells[name, "usp"] | ~cells[name, "policy"])
        assert asr.asr[ADAPTIVE_WORST] == pytest.approx(broken.sum().item() / clean.sum().item())
    assert rein_ead[ADAPTIVE_WORST] >= max(rein_ead["usp"], rein_ead["policy"])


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
