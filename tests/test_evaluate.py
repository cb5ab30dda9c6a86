"""The evaluation grid: shared and per-defender attacks, and the adaptive worst case."""

import dataclasses
import json

import pytest
import torch

from conftest import ONE_CLIMB
from reinead.defenses.base import Embodiment, Undefended
from reinead.eval.cells import Cell, cell_from_record, cell_record, judge
from reinead.eval.detection import DetectionResult
from reinead.eval.grid import Grid, evaluate
from reinead.eval.intervals import wilson_interval
from reinead.eval.report import fusion_table
from reinead.eval.scenes import held_out_scenes
from reinead.eval.scoring import (
    ADAPTIVE_WORST,
    WORST_CASE,
    DefenderResult,
    attack_success_rate,
    summary,
)
from reinead.eval.tasks import task_evaluation
from reinead.tasks.detection import Detection
from reinead.world.dynamics import OrbitDynamics


@pytest.fixture(scope="module")
def undefended(small_world, small_backbone):
    task, backbone = small_backbone
    return Undefended(Embodiment(small_world, backbone, task, OrbitDynamics()))


def test_wilson_interval_by_hand():
    """z = 1.96 on 10 trials: 5 successes give 0.5 -+ 0.2634, none give [0, 0.2775] (not [0, 0])."""
    assert wilson_interval(5, 10) == pytest.approx([0.2366, 0.7634], abs=1e-4)
    assert wilson_interval(0, 10) == pytest.approx([0.0, 0.2775], abs=1e-4)
    assert wilson_interval(10, 10) == pytest.approx([0.7225, 1.0], abs=1e-4)
    assert wilson_interval(0, 0) == [0.0, 1.0]


def test_attack_success_rate_by_hand():
    clean = torch.tensor([True, True, True, False])
    attacked = torch.tensor([False, True, False, False])
    assert attack_success_rate(clean, attacked) == 2 / 3
    assert attack_success_rate(torch.zeros(3, dtype=torch.bool), attacked[:3]) == 0.0


def test_every_threat_breaks_the_trained_run_and_the_worst_case_is_the_union(trained_run, tmp_path):
    """On the trained run, one attack of each threat reaches an ASR above zero on the undefended
    backbone, and an adaptive one on Rein-EAD too (RGF's 61 queries broke none of Rein-EAD's 10
    scenes on one machine's run, and none at 121 either, so the query attack is not required to), and
    `adaptive_worst` is exactly the scenes that either adaptive attack broke, counted from the
    cells by hand; `worst_case` those that any attack broke, and no defender's adaptive worst case
    is below its white-box or transfer column by more than one scene."""
    trained, defenses = trained_run
    data = held_out_scenes(trained.world, defenses["rein_ead"].dynamics, seed=1)
    attacks = {"pgd": {"steps": 5}, "transfer": {"steps": 5, "samples": 2, "surrogate_epochs": 10},
               "rgf": {"queries": 61, "samples": 5, "alpha": 0.05}, "usp": {"steps": 5, "samples": 1, **ONE_CLIMB},
               "policy": {"steps": 5, "samples": 1, **ONE_CLIMB}}
    chosen = [defenses["undefended"], defenses["rein_ead"]]
    results = evaluate(trained.world, chosen, attacks, data, log=lambda line: None, folder=tmp_path)
    undefended, rein_ead = results["undefended"].asr, results["rein_ead"].asr
    assert undefended["pgd"] > 0 and undefended["transfer"] > 0 and undefended["rgf"] > 0
    assert max(rein_ead["usp"], rein_ead["policy"]) > 0
    assert undefended["pgd"] > rein_ead["pgd"]  # the transferred white-box patch hurts the mover less
    cells = {(c.defense, c.attack): torch.tensor(c.correct[0])
             for c in map(cell_from_record, map(json.loads, (tmp_path / "cells.jsonl").read_text().splitlines()))}
    for name, result in results.items():
        clean = cells[name, "clean"]
        broken = clean & (~cells[name, "usp"] | ~cells[name, "policy"])
        assert result.asr[ADAPTIVE_WORST] == pytest.approx(broken.sum().item() / clean.sum().item())
        anything = clean & ~torch.stack([cells[name, attack] for attack in attacks]).all(0)
        assert result.asr[WORST_CASE] == pytest.approx(anything.sum().item() / clean.sum().item())
        assert result.robust_accuracy == pytest.approx((clean & ~anything).float().mean().item())
        assert result.scenes == len(clean)
        low, high = result.intervals[WORST_CASE]
        assert low <= result.asr[WORST_CASE] <= high and high - low > 0.1  # 12 scenes: wide
    assert rein_ead[ADAPTIVE_WORST] >= max(rein_ead["usp"], rein_ead["policy"])
    for name, result in results.items():  # warm-started, the adaptive attacks beat the transferred patches
        one_scene = 1 / cells[name, "clean"].sum().item()
        assert result.asr[ADAPTIVE_WORST] >= max(result.asr["pgd"], result.asr["transfer"]) - one_scene - 1e-9, name
    assert undefended[WORST_CASE] >= max(undefended[a] for a in attacks)


def test_a_stopped_grid_resumes_with_the_cells_it_had_not_finished(small_world, undefended, tmp_path):
    from reinead.defenses.random_movement import RandomMovement

    moving = RandomMovement(Embodiment(small_world, undefended.backbone, undefended.task, OrbitDynamics(horizon=2)), 2)
    data = held_out_scenes(small_world, OrbitDynamics(), seed=1)
    attacks = {"fgsm": {}, "usp": {"steps": 2, "samples": 1, **ONE_CLIMB}}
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


def test_a_cell_keeps_per_scene_what_its_task_reads_and_reads_back_as_it_was(trained_run, tmp_path):
    """In cells.jsonl each draw's right answers are a string of 0 and 1, the final outputs are kept
    only for a task scored on them (detection's AP), the states of the first draw alone in whole degrees; a cell
    reads back equal to the one judged, and a line of the older form (booleans, every draw's
    states and answers) reads back as it was."""
    trained, defenses = trained_run
    data = held_out_scenes(trained.world, defenses["rein_ead_random"].dynamics, seed=1, limit=5)
    cell = judge(defenses["rein_ead_random"], data, None, seed=0, draws=3, attack="clean")
    assert cell.answers == [] and not trained.task.scored_on_answers and Detection.scored_on_answers
    assert len(cell.correct) == 3 and len(cell.states) == 1 and len(cell.states[0][0]) == 5
    assert all(isinstance(angle, int) for step in cell.states[0] for state in step for angle in state)  # degrees
    record = cell_record(cell)
    assert all(isinstance(draw, str) and set(draw) <= {"0", "1"} and len(draw) == 5 for draw in record["correct"])
    assert cell_from_record(json.loads(json.dumps(record))) == cell
    older = {**dataclasses.asdict(cell), "answers": [[[0.5, 0.5]]] * 3, "states": cell.states * 3}
    assert cell_from_record(json.loads(json.dumps(older))) == Cell(**older)
    grid = Grid(tmp_path, log=lambda line: None)
    grid.add(cell)
    again = Grid(tmp_path, log=lambda line: None)
    again.load()
    assert again.cells["rein_ead_random", "clean"] == cell


def test_a_moving_classifiers_clean_answer_is_read_against_the_softmax_average_of_its_views(trained_run, noise_patch):
    """Random movement's answer is the backbone's softmax averaged over its views, so its clean
    cell's view average is its own answer, draw by draw; a learned perception model's is kept per
    draw beside its answer, and the report's table sets them side by side; neither a single view
    nor a patched cell keeps one."""
    trained, defenses = trained_run
    data = held_out_scenes(trained.world, defenses["random_movement"].dynamics, seed=1, limit=8)
    cells = {(name, "clean"): judge(defenses[name], data, None, seed=0, draws=3, attack="clean")
             for name in ("undefended", "random_movement", "rein_ead_random")}
    moving, learned = cells["random_movement", "clean"], cells["rein_ead_random", "clean"]
    assert moving.view_average == moving.correct and len(moving.view_average) == 3
    assert len(learned.view_average) == 3 and all(len(draw) == 8 for draw in learned.view_average)
    assert cells["undefended", "clean"].view_average == []
    patches = noise_patch.expand(len(data.patched), -1, -1, -1)
    assert judge(defenses["random_movement"], data, patches, seed=0, draws=1, attack="noise").view_average == []
    assert cell_from_record(json.loads(json.dumps(cell_record(learned)))) == learned
    results = summary(cells, list(dict.fromkeys(name for name, _ in cells)), [])
    assert results["undefended"].view_average_accuracy is None
    average = sum(map(sum, learned.view_average)) / 24
    assert results["rein_ead_random"].view_average_accuracy == pytest.approx(average)
    table = fusion_table(results)
    assert f"| rein_ead_random | {100 * results['rein_ead_random'].clean_accuracy:.1f} | {100 * average:.1f} |" in table
    assert f"undefended first view: {100 * results['undefended'].clean_accuracy:.1f} %" in table
    assert "| random_movement |" in table and "| undefended |" not in table


def test_each_task_has_its_table_of_a_block():
    asr = DefenderResult(0.9, [0.9], asr={"eot": 0.25})
    assert "| undefended | 90.0 | 25.0 |" in task_evaluation("classification").table({"undefended": asr}, {})
    counted = DefenderResult(0.5, [0.5], asr={"eot": 0.25, WORST_CASE: 0.5}, scenes=10, robust_accuracy=0.25,
                             intervals={"clean_accuracy": wilson_interval(5, 10), "eot": [0.1, 0.4]})
    table = task_evaluation("classification").table({"rein_ead": counted}, {})
    assert "| rein_ead | 50.0 [24, 76] | 25.0 [10, 40] | 50.0 | 25.0 |" in table
    assert "WORST_CASE (all)" in table and "on 10 held-out scenes" in table and "Robust acc (%)" in table
    modes = DefenderResult(0.5, [0.5], asr={"dodging_eot": 0.25, f"dodging_{WORST_CASE}": 0.5})
    assert "DODGING_WORST_CASE (all)" in task_evaluation("classification").table({"ead": modes}, {})
    ap = DetectionResult(0.5, ap={"eot": 0.125})
    assert "| undefended | 50.0 | 12.5 |" in task_evaluation("detection").table({"undefended": ap}, {})
    halves = {"Impersonation": "table one", "Dodging": "table two"}
    assert task_evaluation("verification").table({}, halves) == "Impersonation\n\ntable one\nDodging\n\ntable two"


def test_warm_start_takes_each_scenes_best_candidate(trained_run):
    """Noise or a shared attack's patch, scene by scene, whichever raises the defender's final loss
    most; rated once per defender for all its adaptive attacks, without drawing from the attack's
    random source; the non-adaptive attacks start from noise."""
    from reinead import streams
    from reinead.attacks import AttackResult, create_attack
    from reinead.attacks.base import AttackCost
    from reinead.eval.cells import attack_target
    from reinead.eval.grid import Grid

    trained, defenses = trained_run
    data = held_out_scenes(trained.world, defenses["rein_ead"].dynamics, seed=1)
    grid = Grid()
    attack = create_attack("usp", steps=1, samples=1)
    assert grid.warm_start(attack, attack_target(defenses["rein_ead"], data, 5), 32) is None  # nothing shared
    shared = torch.rand(len(data.patched), 3, 32, 32, generator=torch.Generator().manual_seed(9))
    grid.shared["mim"] = AttackResult(shared, torch.zeros(len(shared)), [], AttackCost(1, 1, 0.0, 0.0))
    target = attack_target(defenses["rein_ead"], data, 5)
    start = grid.warm_start(attack, target, 32)
    assert torch.equal(target.generator.get_state(), streams.generator(5, "attack").get_state())  # untouched
    by_hand = attack_target(defenses["rein_ead"], data, 5)  # the same draws: noise, then the candidates' episodes
    noise = torch.rand(shared.shape, generator=by_hand.generator)
    from_noise = by_hand.final_loss(noise)
    use_shared = by_hand.final_loss(shared) > from_noise
    assert 0 < use_shared.sum() < len(shared)  # both kinds of start are chosen somewhere
    assert torch.equal(start, torch.where(use_shared.view(-1, 1, 1, 1), shared, noise))
    perception = create_attack("perception", steps=1, samples=1)  # another adaptive attack: the same start
    assert torch.equal(grid.warm_start(perception, attack_target(defenses["rein_ead"], data, 5), 32), start)
    assert grid.warm_start(create_attack("rgf"), target, 32) is None


def test_the_overhead_counts_every_network_a_defender_runs(undefended, trained_run):
    """The backbone's parameters for a single-view defender (held in its Embodiment), the
    backbone's and the active defender's for Rein-EAD, each network once."""
    from reinead.eval.evaluation import parameter_count

    def count(module):
        return sum(p.numel() for p in module.parameters())

    assert parameter_count(undefended) == count(undefended.backbone) > 0
    trained, defenses = trained_run
    assert parameter_count(defenses["rein_ead"]) == count(trained.backbone) + count(trained.defender)


def test_a_demo_judges_afresh_unless_it_resumes_its_own_run(tmp_path):
    """The demo's cells (`fresh`) are deleted by a new run; `--resume` keeps them for the same config
    and refuses another, without touching them."""
    from reinead.config import to_dict
    from reinead.errors import ConfigError
    from reinead.eval.evaluate_config import EvaluateConfig
    from reinead.eval.evaluation import cell_folder, prepare_output
    from reinead.io import write_json

    config, cells = EvaluateConfig(), cell_folder(tmp_path, fresh=True) / "grid"
    cells.mkdir(parents=True)
    (cells / "cells.jsonl").write_text("a finished cell\n")
    write_json(tmp_path / "config.json", to_dict(config))
    prepare_output(tmp_path, config, resume=True, fresh=True)
    assert (cells / "cells.jsonl").read_text() == "a finished cell\n"
    with pytest.raises(ConfigError, match="another config"):
        prepare_output(tmp_path, EvaluateConfig(seeds=config.seeds + 1), resume=True, fresh=True)
    assert (cells / "cells.jsonl").is_file()
    prepare_output(tmp_path, config, resume=False, fresh=True)
    assert not cells.exists()


def test_a_camera_follower_shares_the_held_attacks_run_only_where_no_patch_can_steer_the_defender():
    """`full_pipeline_camera` on a defender that does not act on what it sees is `full_pipeline`
    (zero gradient through the camera's movement): its cell joins that attack's unit of work; on a
    defender that does, or at other settings of the attack, it runs on its own."""
    from types import SimpleNamespace

    from reinead.attacks import create_attack
    from reinead.eval.units import merge_followers

    seeing, blind = SimpleNamespace(name="seeing", steered_by_views=True), SimpleNamespace(name="blind",
                                                                                          steered_by_views=False)
    built = {name: create_attack(name, steps=3) for name in ("full_pipeline", "full_pipeline_camera", "policy")}
    units = [[(defense, "clean")] for defense in (seeing, blind)]
    units += [[(defense, name)] for name in built for defense in (seeing, blind)]
    merged = [[(defense.name, name) for defense, name in unit] for unit in merge_followers(units, built)]
    assert merged == [[("seeing", "clean")], [("blind", "clean")], [("seeing", "full_pipeline")],
                      [("blind", "full_pipeline"), ("blind", "full_pipeline_camera"), ("blind", "policy")],
                      [("seeing", "full_pipeline_camera")], [("seeing", "policy")]]
    built["full_pipeline_camera"] = create_attack("full_pipeline_camera", steps=5)
    assert len(merge_followers([[(blind, name)] for name in built], built)) == 2  # the camera follower differs now
    built["policy"] = create_attack("policy", steps=3, restarts=1)
    assert len(merge_followers([[(blind, name)] for name in built], built)) == 3  # and so does the policy attack


def test_a_follower_judged_from_the_held_attacks_run_reads_as_that_attack(trained_run, tmp_path):
    """Uniform actions cannot be steered by a patch: the grid runs the full pipeline once for them
    and judges both cells from its patches, which answer alike."""
    trained, defenses = trained_run
    data = held_out_scenes(trained.world, defenses["rein_ead"].dynamics, seed=1, limit=4)
    lines = []
    attacks = {"full_pipeline": {"steps": 2, "samples": 2, **ONE_CLIMB},
               "full_pipeline_camera": {"steps": 2, "samples": 2, **ONE_CLIMB}}
    evaluate(trained.world, [defenses["rein_ead_random"]], attacks, data, log=lines.append, folder=tmp_path)
    assert any("full_pipeline against rein_ead_random = rein_ead_random (full_pipeline_camera):" in line
               for line in lines), lines
    cells = {c["attack"]: c for c in map(json.loads, (tmp_path / "cells.jsonl").read_text().splitlines())}
    assert cells["full_pipeline"]["correct"] == cells["full_pipeline_camera"]["correct"]
    assert cells["full_pipeline"]["objective"] == cells["full_pipeline_camera"]["objective"]
