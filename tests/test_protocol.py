"""The evaluation protocol of a randomised defender: disjoint random streams, the expectation over
the defender's own draws, restarts and selection, convergence, and the worst-draw figures."""

import pytest
import torch

from conftest import ONE_CLIMB
from reinead import streams
from reinead.attacks import create_attack
from reinead.attacks.ascent import LEVELLED, sign_gradient_ascent, tail_gain
from reinead.defenses.base import Embodiment
from reinead.defenses.random_movement import RandomMovement
from reinead.eval.grid import evaluate
from reinead.eval.report import markdown_table
from reinead.eval.scenes import held_out_scenes
from reinead.eval.scoring import ADAPTIVE_WORST, ANY_DRAW, DefenderResult
from reinead.world.dynamics import OrbitDynamics


def test_streams_are_distinct_by_name_and_key_and_repeat_by_seed():
    seeds = {streams.stream_seed(0, name, *key) for name in streams.STREAMS for key in ((), (0,), (1,))}
    assert len(seeds) == 3 * len(streams.STREAMS)
    assert streams.stream_seed(7, "judge", 3) == streams.stream_seed(7, "judge", 3)
    assert streams.stream_seed(7, "judge", 3) != streams.stream_seed(8, "judge", 3)
    first = torch.rand(4, generator=streams.generator(0, "attack"))
    assert torch.equal(first, torch.rand(4, generator=streams.generator(0, "attack")))


def test_tail_gain_by_hand():
    """A steady climb of 100 iterations: the last tenth's mean (95.5) is 10 above the one before
    (85.5), a share 10 / 95.5 of its rise; a climb flat over its last fifth gains nothing; a climb
    that never rose has nothing left to follow."""
    assert abs(tail_gain(list(range(101))) - 10 / 95.5) < 1e-12
    assert tail_gain([*range(81), *[80] * 20]) == 0.0
    assert tail_gain([1.0] * 50) == 0.0
    assert tail_gain([0.0, 1.0]) == 1.0  # too short to judge


def test_a_climb_runs_its_least_steps_then_stops_when_it_levels_off_or_at_its_cap():
    mask = torch.ones(1, 4, 4)
    start = torch.full((2, 3, 4, 4), 0.5)

    def towards(target: float):
        return lambda patches: -(patches - target).pow(2).mean(dim=(1, 2, 3))

    levelled = sign_gradient_ascent(towards(0.8), start, mask, 20, 0.01, 0.0, "test", max_steps=500)
    assert 20 <= levelled.iterations < 500 and not levelled.capped and levelled.final_gain < LEVELLED
    assert torch.allclose(levelled.best, torch.full_like(start, 0.8), atol=0.02)
    slow = sign_gradient_ascent(towards(1.0), start, mask, 20, 1e-4, 0.0, "test", max_steps=60)
    assert slow.iterations == 60 and slow.capped and slow.final_gain >= LEVELLED
    fixed = sign_gradient_ascent(towards(0.8), start, mask, 20, 0.01, 0.0, "test")
    assert fixed.iterations == 20 and not fixed.capped


def moving_defender(small_world, small_backbone, horizon=2):
    task, backbone = small_backbone
    return RandomMovement(Embodiment(small_world, backbone, task, OrbitDynamics(horizon=horizon)), horizon)


def test_no_judge_draw_replays_a_draw_an_attack_saw(small_world, small_backbone, monkeypatch):
    """Every action random movement takes in an evaluation (the attacks' climbs, restarts and
    selection, the warm start's rating, the judge's draws) is recorded; none the judge saw is one
    an attack saw. With the old seeding (the attack's source at seed + 1, judge draw k at seed + k)
    the attack's first draws were judge draw 1's."""
    defender = moving_defender(small_world, small_backbone)
    data = held_out_scenes(small_world, defender.dynamics, seed=1, limit=3)
    seen = {"attack": [], "judge": []}
    phase = {"now": "attack"}
    respond = RandomMovement.respond

    def recording(self, scenes, patches, initial_states, generator=None, actions=None, **kwargs):
        response = respond(self, scenes, patches, initial_states, generator, actions, **kwargs)
        if actions is None:
            seen[phase["now"]].append(response.actions.detach().clone())
        return response

    import reinead.eval.cells as cells
    judge = cells.correct_per_step

    def judging(*args, **kwargs):
        phase["now"] = "judge"
        try:
            return judge(*args, **kwargs)
        finally:
            phase["now"] = "attack"

    monkeypatch.setattr(RandomMovement, "respond", recording)
    monkeypatch.setattr(cells, "correct_per_step", judging)
    attacks = {"fgsm": {}, "usp": {"steps": 2, "samples": 2, "restarts": 2, "selection_draws": 4, "max_steps": 0},
               "full_pipeline": {"steps": 2, "samples": 2, "restarts": 2, "selection_draws": 4, "max_steps": 0}}
    evaluate(small_world, [defender], attacks, data, seed=0, log=lambda line: None, seeds=3)
    assert seen["attack"] and len(seen["judge"]) == 3 * (1 + len(attacks))
    attack_rows = {tuple(row.flatten().tolist()) for actions in seen["attack"] for row in actions.unbind(1)}
    judge_rows = {tuple(row.flatten().tolist()) for actions in seen["judge"] for row in actions.unbind(1)}
    assert not attack_rows & judge_rows


def test_a_single_attack_judges_a_randomised_defender_on_the_protocols_draws(small_world, small_backbone):
    """`reinead attack`'s judging is the evaluation's: a stochastic defender on JUDGE_DRAWS judge
    draws (its expected and worst-draw ASR, as the grid's cells give them), a deterministic one once."""
    from reinead.defenses.base import Undefended
    from reinead.eval.attack_report import attack_defense
    from reinead.eval.cells import JUDGE_DRAWS

    defender = moving_defender(small_world, small_backbone)
    data = held_out_scenes(small_world, defender.dynamics, seed=1, limit=4)
    moving = attack_defense(defender, data, "fgsm", {}, seed=0)
    assert moving.clean_correct.shape == moving.attacked_correct.shape == (JUDGE_DRAWS, 4) and moving.draws == 10
    clean, broken = moving.clean_correct, moving.clean_correct & ~moving.attacked_correct
    assert moving.asr == pytest.approx((broken.sum(1) / clean.sum(1)).mean().item())  # each draw's ASR, averaged
    assert moving.asr_any_draw == pytest.approx(broken.any(0).sum().item() / clean.any(0).sum().item())
    fixed = attack_defense(Undefended(defender.body), data, "fgsm", {}, seed=0)
    assert fixed.draws == 1 and fixed.asr_any_draw is None


def test_a_stochastic_defender_without_a_random_source_draws_fresh_entropy(small_world, small_backbone):
    defender = moving_defender(small_world, small_backbone)
    data = held_out_scenes(small_world, defender.dynamics, seed=1, limit=2)
    state = torch.get_rng_state()
    first, second = (defender.respond(data.clean, None, data.initial_states).actions for _ in range(2))
    assert not torch.equal(first, second)  # two calls, two draws
    assert torch.equal(torch.get_rng_state(), state)  # torch's global generator untouched


def test_restarts_and_selection_keep_each_scenes_best_candidate_on_fixed_draws(small_world, small_backbone):
    """Three climbs (from the given start, then two from the restarts stream), each scene's patch
    chosen among their best and last iterates on the selection stream's fixed draws: its value
    there is the highest of the six, and the attack's cost says how its climbs ended."""
    from reinead.eval.cells import attack_target

    defender = moving_defender(small_world, small_backbone)
    data = held_out_scenes(small_world, defender.dynamics, seed=1, limit=3)
    attack = create_attack("full_pipeline", steps=2, samples=2, restarts=3, selection_draws=4, max_steps=0)
    target = attack_target(defender, data, 0)
    result = attack.run(target, 32)
    assert result.cost.restarts == 3 and result.cost.iterations == 6 and not result.cost.capped
    chosen = attack.selection_value(target, result.patches)
    assert torch.allclose(chosen, result.objective)
    rival = torch.rand(3, 3, 32, 32, generator=torch.Generator().manual_seed(5))
    picked, value = attack.select(target, [result.patches, rival])
    rival_value = attack.selection_value(target, rival)
    assert torch.equal(value, torch.maximum(chosen, rival_value))
    assert torch.equal(picked, torch.where((rival_value > chosen).view(-1, 1, 1, 1), rival, result.patches))
    single = create_attack("full_pipeline", steps=2, samples=2, **ONE_CLIMB).run(attack_target(defender, data, 0), 32)
    assert single.cost.restarts == 1 and single.cost.iterations == 2


def test_the_expectation_draws_the_defenders_own_randomness_k_times(small_world, small_backbone, monkeypatch):
    """K episodes of a stochastic defender per evaluation of the objective; one of a deterministic one."""
    from reinead.eval.cells import attack_target

    defender = moving_defender(small_world, small_backbone)
    data = held_out_scenes(small_world, defender.dynamics, seed=1, limit=2)
    calls = []
    respond = RandomMovement.respond
    monkeypatch.setattr(RandomMovement, "respond", lambda self, *a, **k: calls.append(1) or respond(self, *a, **k))
    attack = create_attack("full_pipeline", steps=1, samples=5, **ONE_CLIMB)
    attack.objective(attack_target(defender, data, 0), torch.rand(2, 3, 32, 32))
    assert len(calls) == 5
    defender.stochastic = False
    attack.objective(attack_target(defender, data, 0), torch.rand(2, 3, 32, 32))
    assert len(calls) == 6


def test_k_draws_batched_into_one_render_are_the_k_draws_in_turn(small_world, small_backbone, monkeypatch):
    """With `batch_draws` the defender responds once, to K copies of the B scenes; on a defender whose
    draws barely move the camera, value and gradient are those of the K episodes in turn, scene by
    scene (a copy-major reshape gone wrong mixes the scenes' losses)."""
    from reinead.eval.cells import attack_target

    task, backbone = small_backbone
    still = OrbitDynamics(horizon=2, max_step=(1e-6, 1e-6))
    defender = RandomMovement(Embodiment(small_world, backbone, task, still), 2)
    data = held_out_scenes(small_world, defender.dynamics, seed=1, limit=3)
    patches = torch.rand(3, 3, 32, 32)
    results, calls, respond = [], [], RandomMovement.respond
    monkeypatch.setattr(RandomMovement, "respond",
                        lambda self, scenes, *a, **k: calls.append(len(scenes)) or respond(self, scenes, *a, **k))
    for batched in (False, True):
        calls.clear()
        attack = create_attack("full_pipeline", steps=1, samples=4, batch_draws=batched, **ONE_CLIMB)
        leaf = patches.clone().requires_grad_(True)
        value = attack.objective(attack_target(defender, data, 0), leaf)
        results.append((value.detach(), torch.autograd.grad(value.sum(), leaf)[0]))
        assert calls == ([12] if batched else [3] * 4)
    (value, gradient), (batched_value, batched_gradient) = results
    assert value.shape == batched_value.shape == (3,) and value.std() > 1e-3
    assert torch.allclose(value, batched_value, atol=1e-4)
    assert torch.allclose(gradient, batched_gradient, atol=1e-5 * gradient.abs().max().item())


def test_the_worst_draw_counts_a_scene_broken_on_any_draw():
    """Two draws of three scenes: draw 0 breaks scene 0, draw 1 breaks scene 1; each draw's ASR is
    1/3 (expected 1/3), while two of the three scenes were broken on some draw (2/3)."""
    from reinead.eval.cells import Cell
    from reinead.eval.scoring import summary

    clean = Cell("moving", "clean", [[True, True, True], [True, True, True]], [[1.0], [1.0]], [], {})
    usp = Cell("moving", "usp", [[False, True, True], [True, False, True]], [[0.0], [0.0]], [], {})
    fp = Cell("moving", "full_pipeline", [[True, True, True], [True, True, True]], [[0.0], [0.0]], [], {},
              same_as="usp")
    cells = {(c.defense, c.attack): c for c in (clean, usp, fp)}
    result = summary(cells, ["moving"], ["usp", "full_pipeline"])["moving"]
    assert abs(result.asr["usp"] - 1 / 3) < 1e-6 and abs(result.asr_any_draw["usp"] - 2 / 3) < 1e-6
    assert abs(result.asr_any_draw[ADAPTIVE_WORST] - 2 / 3) < 1e-6 and "usp" + ANY_DRAW in result.intervals
    assert result.same_as == {"full_pipeline": "usp"}
    table = markdown_table({"moving": result})
    assert "= usp" in table and "Worst draw" in table and "| moving | 100.0 [" in table.split("Worst draw")[1]
    assert "66.7" in table.split("Worst draw")[1]
    still = DefenderResult(1.0, [1.0], asr={"usp": 0.5}, attack_cost={"usp": {"final_gain": 0.2}})
    assert "1 of 1 adaptive cells came from runs that stopped at their cap while still gaining" in markdown_table(
        {"moving": still})


def test_the_training_refresh_and_the_iteration_sweep_climb_exactly_their_steps(small_world, small_backbone,
                                                                                 monkeypatch):
    """The protocol's convergence rule, restarts and selection are the evaluation's: the bank refresh
    during training climbs once for its `steps`, and the iteration sweep's settings are exact."""
    import numpy as np

    from reinead.eval.evaluation import exactly
    from reinead.train import oapa

    made = []
    monkeypatch.setattr(oapa, "create_attack", lambda *a, **k: made.append(create_attack(*a, **k)) or made[-1])
    defender = moving_defender(small_world, small_backbone)
    bank = oapa.PatchBank(torch.rand(2, 3, 32, 32), torch.arange(2), torch.zeros(2, 2), torch.zeros(2), "pgd")
    oapa.refresh_patch_bank(bank, small_world, defender, 2, 3, np.random.default_rng(0), torch.Generator(), "usp")
    climb = made[0]  # at or below `steps`, `max_steps` runs every climb exactly `steps`
    assert (climb.steps, climb.restarts, climb.selection_draws) == (3, 1, 0) and climb.max_steps <= climb.steps
    assert exactly(5, "usp", {"samples": 2}) == {"samples": 2, "steps": 5, "max_steps": 0}
    assert exactly(5, "mim", {}) == {"steps": 5}
