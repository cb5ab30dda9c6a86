"""The whole chain as a user runs it: `reinead demo` and `reinead train` on the tiny preset."""

import dataclasses
import json
import shutil
import subprocess
import sys

import numpy as np
import pytest
import torch

from conftest import DETECTION_RUN, ONE_CLIMB, SMALL_RUN, TINY_EVALUATION
from reinead.config import apply_overrides
from reinead.defenses.registry import DEFENSES, DEMO_DEFENSES
from reinead.errors import ConfigError
from reinead.eval.demo import demo_preset, load_demo_config
from reinead.eval.grid import Grid
from reinead.eval.report import percent
from reinead.train.run_config import RunConfig, load_run_config, preset
from reinead.world.dynamics import GEOMETRIES, OrbitDynamics, with_geometry

SMALL = tuple(arg for setting in SMALL_RUN for arg in ("--set", setting))


def reinead(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "reinead", *args], capture_output=True, text=True, cwd=cwd,
                          timeout=600)


@pytest.mark.slow
def test_demo_on_the_tiny_preset_writes_the_promised_report(tmp_path, seed_stages):
    out = seed_stages(tmp_path / "demo", overrides=SMALL_RUN)  # seeded to the offline phase; the command trains on
    (out / "grid").mkdir()
    (out / "grid" / "cells.jsonl").write_text("an evaluation's cells\n")  # a demo judges afresh beside them
    result = reinead("demo", "--preset", "tiny", "--out", str(out), "--set", "world.image_size=32",
                     "--set", "block_fractions=[0.2]", "--set", "block_limit=4",
                     "--set", "further_geometries=[\"visible\"]")
    assert result.returncode == 0, result.stderr[-2000:]
    report = json.loads((out / "results.json").read_text())
    block = report["blocks"]["0.2"]
    assert block["test_scenes"] == 4 and report["test_scenes"] == 12  # the second block's own scenes
    text = (out / "results.md").read_text()
    for figures in [*report["defenders"].values(), *block["defenders"].values()]:
        assert set(figures["asr"]) == {"mim", "eot", "usp", "worst_case"}
        assert figures["clean_accuracy"] == pytest.approx(figures["clean_accuracy_per_step"][-1])  # the last answer
    for name, figures in report["defenders"].items():  # the table shows what results.json holds
        intervals = figures["intervals"]
        cells = [percent(figures["clean_accuracy"], figures["clean_accuracy_std"], intervals["clean_accuracy"])]
        cells += [percent(figures["asr"][a], figures["asr_std"].get(a, 0.0), intervals[a])
                  for a in ("mim", "eot", "usp", "worst_case")]
        cells.append(percent(figures["robust_accuracy"], 0.0, intervals["robust_accuracy"]))
        assert f"| {name} | " + " | ".join(cells) + " |" in text
    assert set(report["defenders"]) == set(block["defenders"]) == set(DEMO_DEFENSES)
    assert "## Patch 20% of the box (4 held-out scenes)" in text
    assert (out / "grid" / "cells.jsonl").read_text() == "an evaluation's cells\n"
    assert (out / "cells" / "grid" / "cells.jsonl").is_file() and (out / "cells" / "blocks" / "0.2").is_dir()
    assert "Patch 20% of the box" in result.stdout
    for name in ("results.md", "accuracy_per_step.png", "visited_states.png", "episode.png", "contact_sheet.png",
                 "view_map.png", "metrics.jsonl", "report.html"):
        assert (out / name).is_file(), name
    views = report["view_map"]  # the paper region: from the front the patch shows, from the side it is edge-on
    assert views["yaws"] == [-90, -45, 0, 45, 90] and set(views["accuracy"]) == {"undefended", "rein_ead_single_view"}
    assert views["patch_visible"][0][2] > 0.9 > 0.1 > views["patch_visible"][0][4]
    assert "## Views of the region" in text
    assert "| rein_ead |" in result.stdout
    # the mean |action| of each step: none for a single view, the sweep's the full yaw bound
    moves = report["defenders"]
    assert moves["rein_ead_single_view"]["mean_abs_action"]["clean"] == []
    assert moves["rein_ead_sweep"]["mean_abs_action"]["eot"] == [[45.0, 0.0], [45.0, 0.0]]
    # USP drives the camera itself: one attack for the perception model under its three policies
    assert "usp against rein_ead_random = rein_ead_sweep = rein_ead_sided_sweep = rein_ead:" in result.stdout
    assert moves["rein_ead_sweep"]["attack_cost"]["usp"] == moves["rein_ead"]["attack_cost"]["usp"]
    assert "visited_states" not in moves["rein_ead"]  # per scene: the cells keep them
    grid = Grid(out / "cells" / "grid", log=lambda line: None)
    grid.load()
    visited = np.array(grid.cells["rein_ead_sweep", "clean"].states[0])
    assert visited.shape == (3, 12, 2) and np.all(visited[-1, :, 0] >= 85)  # at the edge, +-5 of the start
    sided = np.array(grid.cells["rein_ead_sided_sweep", "clean"].states[0])
    assert np.all(np.abs(sided[-1, :, 0]) >= 85) and sided[-1, :, 0].min() < 0 < sided[-1, :, 0].max()
    # the visible setting: its own run and table, in the region where the patch stays in sight, on
    # the backbone and bank of the paper region's run, and its own offline and online phases
    visible = json.loads((out / "visible" / "results.json").read_text())
    assert visible["config"]["run"]["dynamics"]["yaw_range"] == [-35.0, 35.0]
    assert visible["config"]["run"]["pretraining_dynamics"] == report["config"]["run"]["dynamics"]
    for name in ("backbone", "patch_bank"):
        assert (out / "visible" / "checkpoints" / f"{name}.pt").read_bytes() == \
            (out / "checkpoints" / f"{name}.pt").read_bytes()
    offline = [torch.load(folder / "checkpoints" / "defender_offline.pt")["state"] for folder in (out, out / "visible")]
    assert any(not torch.equal(offline[0][key], offline[1][key]) for key in offline[0])
    assert "Geometry visible" in (out / "results.md").read_text() and "Geometry visible" in result.stdout
    assert report["config"]["run"]["dynamics"]["yaw_range"] == [-90.0, 90.0]
    # TensorBoard: the training curves of the phases the command trained, and the report's pictures
    curves, pictures = (read_events(out / "tensorboard" / kind) for kind in ("training", "report"))
    assert [step for step, _ in curves["scalars"]["online/losses/policy"]] == list(range(4))
    assert {"episode", "view_map", "accuracy_per_step", "visible/episode"} <= set(pictures["images"])
    assert "<figcaption>visible/view_map</figcaption>" in (out / "report.html").read_text()


def read_events(folder) -> dict:
    """The scalars (tag -> [(step, value)]) and image tags of the TensorBoard event files in `folder`."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(folder))
    events.Reload()
    tags = events.Tags()
    return {"scalars": {tag: [(e.step, e.value) for e in events.Scalars(tag)] for tag in tags["scalars"]},
            "images": tags["images"]}


def test_the_log_becomes_tensorboard_scalars_once_each_whatever_the_resumes(tmp_path):
    """Each number of a metrics.jsonl line is a scalar of its phase, at its iteration or epoch; a
    torn last line is left out, and writing again (after the next stage) replaces the file, so
    no step appears twice."""
    from reinead.events import write_scalars

    log = tmp_path / "metrics.jsonl"
    lines = [{"phase": "backbone", "epoch": 0, "loss": 2.0}, {"phase": "backbone", "epoch": 1, "loss": 1.0},
             *({"phase": "online", "iteration": i, "losses/policy": 0.1 * i, "charts/final_accuracy": 0.5}
               for i in range(3))]
    log.write_text("".join(json.dumps(line) + "\n" for line in lines) + '{"phase": "onl')
    for _ in range(2):
        write_scalars(log, tmp_path / "board")
    scalars = read_events(tmp_path / "board")["scalars"]
    assert scalars["backbone/loss"] == [(0, 2.0), (1, 1.0)]
    assert [(step, round(value, 6)) for step, value in scalars["online/losses/policy"]] == [(0, 0.0), (1, 0.1),
                                                                                            (2, 0.2)]
    assert set(scalars) == {"backbone/loss", "online/losses/policy", "online/charts/final_accuracy"}


@pytest.mark.slow
def test_train_refuses_to_overwrite_and_resumes(tmp_path, capsys):
    from reinead.cli import main  # the training as a real command; what follows in-process

    out = tmp_path / "run"
    first = reinead("train", "--preset", "tiny", *SMALL, "--out", str(out), "--set", "online.iterations=2")
    assert first.returncode == 0, first.stderr[-2000:]
    assert (out / "checkpoints" / "defender_online.pt").is_file()
    train = ["train", "--preset", "tiny", *SMALL, "--out", str(out)]
    assert main(train) == 2 and "--resume" in capsys.readouterr().err
    assert main([*train, "--resume"]) == 2 and "another config" in capsys.readouterr().err
    assert main([*train, "--resume", "--set", "online.iterations=2"]) == 0


def test_config_file_and_overrides(tmp_path):
    path = tmp_path / "run.yaml"
    path.write_text("online:\n  iterations: 7\n  reward: entropy\ndynamics:\n  yaw_range: [-20, 20]\n")
    config = load_run_config("tiny", path, ["offline.lr=0.01"])
    assert config.online.iterations == 7 and config.online.reward == "entropy"
    assert config.dynamics.yaw_range == (-20, 20) and config.offline.lr == 0.01
    assert config.world == preset("tiny").world  # untouched sections keep the preset
    with pytest.raises(ConfigError, match="has no field iterationz"):
        apply_overrides(RunConfig, config, ["online.iterationz=3"])
    with pytest.raises(ConfigError, match="inverted"):
        apply_overrides(RunConfig, config, ["dynamics.pitch_range=[30, 0]"])
    path.write_text("online: [1, 2]\n")
    with pytest.raises(ConfigError, match="mapping"):
        load_run_config("tiny", path, [])


def changed_fields(data: dict, config, default, where: str = "") -> list[str]:
    """The fields a preset file sets, each with whether it differs from the default (recursing
    into sections)."""
    found = []
    for name, value in data.items():
        mine, theirs = getattr(config, name), getattr(default, name)
        if isinstance(value, dict) and dataclasses.is_dataclass(mine):
            found += changed_fields(value, mine, theirs, f"{where}{name}.")
        else:
            found.append(f"{where}{name} {'changed' if mine != theirs else 'repeats the default'}")
    return found


@pytest.mark.parametrize("kind", ["run", "demo", "evaluate"])
def test_every_preset_is_a_yaml_file_that_writes_only_what_differs_from_the_defaults(kind, tmp_path):
    """Each shipped preset loads, sets no field to its default (each default is written once), and
    copied as a user's `--config` file on top of the same preset, changes nothing. The demo's
    presets are the run presets' judging, one of each name."""
    from reinead.config import load_yaml, preset_names
    from reinead.eval import demo, evaluate_config
    from reinead.train import run_config

    folder, load, read, default = {
        "run": (run_config.PRESET_FOLDER, run_config.preset, load_run_config, RunConfig()),
        "demo": (demo.PRESET_FOLDER, demo.demo_preset, demo.load_demo_config, None),
        "evaluate": (evaluate_config.PRESET_FOLDER, evaluate_config.evaluate_preset,
                     evaluate_config.load_evaluate_config, evaluate_config.EvaluateConfig())}[kind]
    names = preset_names(folder)
    assert names == (("ablation", "full", "quick", "standard", "tiny") if kind == "evaluate" else
                     ("demo", "full", "meshes", "paper", "tiny"))
    for name in names:
        data = load_yaml(folder / f"{name}.yaml")
        base = demo.demo_defaults(name) if kind == "demo" else default
        changed = changed_fields(data, load(name), base)
        assert all(entry.endswith(" changed") for entry in changed), (name, changed)
        copy = tmp_path / f"{name}.yaml"
        copy.write_text((folder / f"{name}.yaml").read_text())
        assert read(name, copy, []) == load(name)
    with pytest.raises(ConfigError, match=f"unknown {'evaluate ' if kind == 'evaluate' else ''}preset 'huge'; "
                                          f"choose from {', '.join(names)}"):
        read("huge", None, [])


def test_a_list_picks_from_the_attacks_and_a_run_name_starts_from_that_run_preset(tmp_path):
    """`attacks: [names]` keeps those of the attacks below it, at their budgets; an evaluate file's
    `run: NAME` is that run preset, in the evaluation's task."""
    from reinead.eval.evaluate_config import load_evaluate_config

    config = load_demo_config("tiny", None, ['attacks=["usp", "mim"]'])
    tiny = demo_preset("tiny").attacks
    assert config.attacks == {"usp": tiny["usp"], "mim": tiny["mim"]}
    with pytest.raises(ConfigError, match="attacks picks pgd, which it does not have; it has mim, eot, usp"):
        load_demo_config("tiny", None, ['attacks=["pgd"]'])
    path = tmp_path / "evaluate.yaml"
    path.write_text("run: full\ntest_limit: 4\n")
    evaluation = load_evaluate_config("tiny", path, [], "detection")
    assert evaluation.test_limit == 4 and evaluation.run.backbone == preset("full").backbone
    assert evaluation.run.task == "detection" and evaluation.run.dynamics.yaw_range == (-60, 60)
    assert evaluation.attacks == load_evaluate_config("tiny", None, [], "detection").attacks


def test_the_run_sections_may_stand_beside_the_evaluation_fields_or_under_run(tmp_path):
    """A demo config file's way (`online:` beside `test_limit:`) and an override's (`online.lr=...`)
    set the run's settings, the same as under `run`; a section neither config has is refused."""
    beside, under = tmp_path / "beside.yaml", tmp_path / "under.yaml"
    beside.write_text("test_limit: 5\nonline: {iterations: 7}\nseed: 3\n")
    under.write_text("test_limit: 5\nrun: {online: {iterations: 7}, seed: 3}\n")
    config = load_demo_config("tiny", beside, ["online.lr=0.002"])
    assert config == load_demo_config("tiny", under, ["run.online.lr=0.002"])
    assert (config.test_limit, config.run.online.iterations, config.run.seed, config.run.online.lr) == (5, 7, 3, 0.002)
    assert config.run.world == demo_preset("tiny").run.world
    with pytest.raises(ConfigError, match="has no field onlne"):
        load_demo_config("tiny", None, ["onlne.lr=0.1"])


def test_each_task_runs_in_the_paper_region_with_the_papers_rein_ead_and_the_demo_beside_the_sided_variant():
    demo = load_demo_config("demo", None, [])
    assert demo.run.world.shades == 3 and demo.run.world.patch_fraction == 0.2
    assert demo.further_geometries == () and demo.test_limit == 72
    assert (demo.run.dynamics.yaw_range, demo.run.dynamics.pitch_range) == ((-90, 90), (0, 90))
    for run in (demo.run, preset("paper")):  # the paper's pi(b_t) on the OAPA bank alone
        assert (run.defender.sided, run.defender.policy_input, run.online.refresh_every) == (False, "belief", 0)
    assert demo.defenders == (*DEMO_DEFENSES[:-1], "rein_ead_tour", "rein_ead", "rein_ead_sided_random",
                              "rein_ead_sided")
    assert (demo.baselines.sided.policy_input, demo.baselines.sided.refresh_every) == ("state", 20)
    regions = {"verification": ((-20, 20), (-14, 14)), "detection": ((-60, 60), (0, 30))}
    for task, region in regions.items():
        config = load_demo_config("demo", None, [], task)
        assert config.further_geometries == () and config.run.online.r_patch == 0.4
        assert (config.run.dynamics.yaw_range, config.run.dynamics.pitch_range) == region
        assert (config.run.defender.sided, config.run.defender.policy_input) == (False, "belief")
        assert config.defenders == DEMO_DEFENSES  # the sided variant was measured on classification alone
    for name in GEOMETRIES:  # every edge two actions from the front view (visible: the demo's four)
        dynamics = with_geometry(OrbitDynamics(), name)
        actions = 4 if name == "visible" else 2
        assert np.all(np.abs(np.concatenate([dynamics.low, dynamics.high])) <= actions * np.tile(dynamics.max_step, 2))
    with pytest.raises(ConfigError, match="unknown geometry"):
        load_demo_config("demo", None, ["further_geometries=[\"sideways\"]"])
    assert load_run_config("tiny", None, [], "detection").world.train_instances == preset("tiny").world.train_instances
    with pytest.raises(ConfigError, match="patch fraction must lie in"):
        load_demo_config("demo", None, ["block_fractions=[0.9]"])


def test_a_device_this_machine_lacks_is_refused_before_anything_is_written(tmp_path, capsys):
    from reinead.cli import main

    assert main(["demo", "--preset", "tiny", "--out", str(tmp_path / "d"), "--device", "cuda:7"]) == 2
    assert "device" in capsys.readouterr().err
    assert not (tmp_path / "d").exists()
    assert main(["train", "--preset", "tiny", "--out", str(tmp_path / "t"), "--device", "tpu"]) == 2
    assert "device" in capsys.readouterr().err


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory, seed_stages):
    out = seed_stages(tmp_path_factory.mktemp("tiny") / "run", overrides=SMALL_RUN)
    result = reinead("train", "--preset", "tiny", *SMALL, "--out", str(out), "--set", "online.iterations=2",
                     "--resume")
    assert result.returncode == 0, result.stderr[-2000:]
    return out


def test_the_cache_capacity_bounds_the_run_world_and_no_artefact_depends_on_it(tiny_run, tmp_path):
    """A run's `cache_capacity` reaches its world's caches; it changes no result, so a trained run
    with another capacity is reused whole and trains nothing."""
    import shutil

    from reinead.train.stage_checkpoints import reusable
    from reinead.train.stages import train_stages

    config = load_run_config("tiny", None, [*SMALL_RUN, "online.iterations=2", "cache_capacity=3"])
    assert reusable(tiny_run, config)
    copy = tmp_path / "run"
    shutil.copytree(tiny_run, copy)
    log = (copy / "metrics.jsonl").read_text()
    trained = train_stages(config, copy, log=lambda line: None)
    assert trained.world.cache_capacity == 3 and (copy / "metrics.jsonl").read_text() == log


def test_a_run_with_another_seed_reuses_the_backbone_and_bank_even_from_an_older_checkpoint(tiny_run, tmp_path):
    """The backbone and OAPA stages do not depend on the run's seed (`STAGE_SECTIONS`): a run that
    differs in it alone takes them, also from checkpoints saved when their key held the seed
    (`RETIRED_SECTIONS`), and trains its own offline phase."""
    from reinead.train.stage_checkpoints import Checkpoints, share_stages

    config = load_run_config("tiny", None, [*SMALL_RUN, "online.iterations=2"])
    older = tmp_path / "older"
    shutil.copytree(tiny_run / "checkpoints", older / "checkpoints")
    for name in ("backbone", "patch_bank"):  # as older runs saved them: the run's seed in the key
        path = older / "checkpoints" / f"{name}.pt"
        saved = torch.load(path, weights_only=True)
        saved["config"] = {**saved["config"], "seed": 0}
        torch.save(saved, path)
    reseeded = dataclasses.replace(config, seed=1)
    share_stages(older, tmp_path / "reseeded", reseeded)
    copied = sorted(path.name for path in (tmp_path / "reseeded" / "checkpoints").iterdir())
    assert copied == ["backbone.pt", "patch_bank.pt"]  # the offline phase depends on the seed
    assert Checkpoints(older / "checkpoints", reseeded).load("backbone", "backbone") is not None
    with pytest.raises(ConfigError, match="another config"):  # a stage that depends on the seed
        Checkpoints(older / "checkpoints", reseeded).load("defender_offline", "offline")


def test_attack_lists_the_registry(capsys):
    from reinead.attacks import ATTACKS
    from reinead.cli import main

    assert main(["attack", "--list"]) == 0 and capsys.readouterr().out.split() == sorted(ATTACKS)


@pytest.mark.slow
def test_attack_a_trained_defender_writes_patches_success_and_cost(tiny_run, tmp_path, monkeypatch):
    monkeypatch.setenv("REINEAD_PROGRESS_SECONDS", "1e-9")  # a progress line after every step
    out = tmp_path / "pgd"
    result = reinead("attack", "--attack", "pgd", "--run", str(tiny_run), "--defense", "rein_ead_random",
                     "--preset", "quick", "--limit", "4", "--out", str(out))
    assert result.returncode == 0, result.stderr[-2000:]
    report = json.loads((out / "results.json").read_text())
    assert report["attack"] == "pgd" and report["defense"] == "rein_ead_random" and report["params"] == {"steps": 10}
    scenes = report["scenes"]  # each scene's shares of the 10 judge draws of the uniform actions
    assert report["judge_draws"] == 10 and len(scenes) == 4
    assert all(s["success"] <= min(s["clean_correct"], 1 - s["attacked_correct"]) + 1e-9 for s in scenes)
    assert all(s["broken_on_some_draw"] == (s["success"] > 0) for s in scenes)
    some_clean = sum(s["clean_correct"] > 0 for s in scenes)
    assert report["asr_any_draw"] == pytest.approx(sum(s["broken_on_some_draw"] for s in scenes) / some_clean)
    assert report["asr_any_draw"] >= report["asr"]
    assert report["cost"]["iterations"] == 10 and len(report["objective"]) == 11
    saved = torch.load(out / "patches.pt", weights_only=True)
    assert saved["patches"].shape == (4, 3, 32, 32)
    assert (out / "patches.png").is_file() and "| pgd | rein_ead_random | 4 | 10 |" in result.stdout
    assert "pgd steps: 10/10 (100 %)" in result.stderr

    star = tmp_path / "star"
    result = reinead("attack", "--attack", "usp", "--defender",  # the flag's older name still works
                     str(tiny_run / "checkpoints" / "defender_online.pt"),
                     "--defense", "undefended", "--set", "steps=2", "--set", "samples=1", "--shape", "star",
                     "--fraction", "0.3", "--limit", "2", "--out", str(star))
    assert result.returncode == 0, result.stderr[-2000:]
    report = json.loads((star / "results.json").read_text())
    assert report["patch_shape"] == "star" and report["patch_fraction"] == 0.3 and report["defense"] == "undefended"
    mask = torch.load(star / "patches.pt", weights_only=True)["mask"]
    assert 0.2 < mask.mean() < 0.8  # the star's texels, not the rectangle's


@pytest.mark.slow
@pytest.mark.parametrize(("args", "message"), [
    (["--attack", "pgd", "--defense", "jpeg"], "unknown defense 'jpeg'"),
    (["--attack", "deepfool"], "unknown attack 'deepfool'"),
    (["--attack", "mim", "--set", "alpha=2"], "alpha must lie in (0, 1]"),
    (["--attack", "mim", "--shape", "blob"], "unknown patch shape 'blob'"),
])
def test_attack_refuses_bad_input_and_writes_nothing(tiny_run, tmp_path, capsys, args, message):
    from reinead.cli import main  # in-process: the real command's refusals are tests/test_bad_input.py's

    out = tmp_path / "out"
    assert main(["attack", "--defender", str(tiny_run), "--out", str(out), *args]) == 2
    error = capsys.readouterr().err
    assert message in error, error[-2000:]
    assert not out.exists()


@pytest.mark.slow
def test_evaluate_writes_every_defender_and_resumes(tiny_evaluation):
    report = json.loads((tiny_evaluation / "results.json").read_text())
    assert list(report["defenders"]) == ["undefended", "random_movement", "jpeg", "lgs", "pad", "sac", "sac_dagger",
                                         "pz", "pz_dagger", "doa", "ead", "rein_ead_single_view",
                                         "rein_ead_random", "rein_ead_sweep", "rein_ead_sided_sweep", "rein_ead_tour",
                                         "rein_ead", "rein_ead_sided_random", "rein_ead_sided"]
    searched = report["baselines"]["tour"]
    assert searched["accuracy"] == max(tour["accuracy"] for tour in searched["tours"]) and len(searched["tours"]) == 25
    for figures in report["defenders"].values():
        assert set(figures["asr"]) == {"eot", "usp", "policy", "adaptive_worst", "worst_case"}
        assert figures["asr"]["adaptive_worst"] >= max(figures["asr"]["usp"], figures["asr"]["policy"])
    assert report["defenders"]["random_movement"]["asr_std"]["eot"] >= 0
    assert set(report["overhead"]["rein_ead"]) == {"parameters", "training_seconds", "training_peak_mib",
                                                   "inference_ms"}
    assert all(0 <= row["training_peak_mib"] < 1e5 for row in report["overhead"].values())  # measured, not NaN
    assert report["sweeps"]["patch_shape"]["settings"] == ["star"]
    for name, figures in report["defenders"].items():  # EoT's own 2 steps: the grid's figure, not run again
        assert report["sweeps"]["iterations"]["asr"][name][1] == figures["asr"]["eot"]
    assert (tiny_evaluation / "sweeps" / "iterations" / "1").is_dir()
    assert not (tiny_evaluation / "sweeps" / "iterations" / "2").exists()
    for name in ("loss_landscape", "asr_patch_fraction", "asr_patch_shape", "asr_iterations"):
        assert (tiny_evaluation / "figures" / f"{name}.png").is_file(), name
    assert "## Computational overhead" in (tiny_evaluation / "results.md").read_text()

    args, cwd = (*TINY_EVALUATION, "--out", "ev"), tiny_evaluation.parent
    again = reinead(*args, cwd=cwd)
    assert again.returncode == 2 and "--resume" in again.stderr
    cells = (tiny_evaluation / "grid" / "cells.jsonl").read_text()
    resumed = reinead(*args, "--resume", cwd=cwd)
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    assert (tiny_evaluation / "grid" / "cells.jsonl").read_text() == cells  # nothing was run twice
    assert json.loads((tiny_evaluation / "results.json").read_text())["defenders"] == report["defenders"]


@pytest.mark.slow
@pytest.mark.parametrize("task", ["verification", "detection"])
def test_evaluate_runs_every_defender_on_the_other_tasks(tmp_path, seed_stages, task):
    folder = tmp_path / "reports" / f"evaluate-{task}"
    run = DETECTION_RUN if task == "detection" else ()  # the detection demo test's run, trained once
    seed_stages(folder, task, run)
    attacks = json.dumps({"eot": {"steps": 1, "samples": 1}, "usp": {"steps": 1, "samples": 1, **ONE_CLIMB}})
    settings = [arg for setting in run for arg in ("--set", f"run.{setting}")]
    result = reinead("evaluate", "--task", task, "--preset", "tiny", "--set", f"attacks={attacks}", "--set", "seeds=1",
                     "--set", "test_limit=6", *settings, cwd=tmp_path)
    assert result.returncode == 0, result.stderr[-2000:]
    report = json.loads((folder / "results.json").read_text())
    assert report["task"] == task and list(report["defenders"]) == list(DEFENSES)
    columns = ({f"{mode}_{a}" for mode in ("impersonation", "dodging") for a in ("eot", "usp", "worst_case")}
               if task == "verification" else {"eot", "usp"})
    for figures in report["defenders"].values():
        values = figures["asr"] if task == "verification" else figures["ap"]
        assert set(values) == columns and all(0.0 <= v <= 1.0 for v in values.values())
    text = (folder / "results.md").read_text()
    assert "## Computational overhead" in text
    assert ("## Dodging" in text) if task == "verification" else (folder / "episode.png").is_file()


@pytest.mark.slow
def test_ablation_trains_every_variant_once_and_shares_the_backbone(tmp_path):
    from reinead.pipeline.ablation import VARIANTS, run_ablation

    small = apply_overrides(RunConfig, preset("tiny"), list(SMALL_RUN))
    table = run_ablation(small, tmp_path, {"eot": {"steps": 1, "samples": 1}}, 6, 2, log=lambda line: None)
    report = json.loads((tmp_path / "results.json").read_text())
    assert list(report["defenders"]) == ["undefended", "random_movement", *VARIANTS]
    assert all(f"| {name} |" in table for name in VARIANTS)
    horizons = {name: torch.load(tmp_path / name / "checkpoints" / "defender_online.pt", weights_only=True)
                ["config"]["dynamics"]["horizon"] for name in VARIANTS}
    assert horizons["policy_model"] == 1 and horizons["multi_step"] == 2
    first = torch.load(tmp_path / "perception_model" / "checkpoints" / "backbone.pt", weights_only=True)
    copied = torch.load(tmp_path / "oapa_pgd" / "checkpoints" / "backbone.pt", weights_only=True)
    assert first["seconds"] == copied["seconds"]  # copied from the first variant, not trained again
    bank = torch.load(tmp_path / "oapa_fgsm" / "checkpoints" / "patch_bank.pt", weights_only=True)
    assert bank["bank"]["attack"] == "fgsm"
    offline = [torch.load(tmp_path / name / "checkpoints" / "defender_offline.pt", weights_only=True)["seconds"]
               for name in ("oapa_pgd", "reward_entropy", "reward_binary", "no_entropy")]
    assert offline[0] == offline[1] == offline[2] != offline[3]  # the rewards' offline phase is oapa_pgd's


@pytest.fixture
def report_folder(tmp_path):
    """A report folder as the demo writes one: results.md with two tables and a section, a picture,
    a figure, a further geometry's report with its picture, and a checkpoints folder's stray PNG."""
    from PIL import Image

    (tmp_path / "results.md").write_text(
        "| defender | Acc | EoT |\n| --- | ---: | ---: |\n| undefended | 93.1 | 80.6 |\n| rein_ead | 91.7 | 6.1 <x> |\n"
        "\n## Views of the region\n\nSome words\non two lines.\n\n| pitch | yaw 0 |\n| ---: | ---: |\n| 0 | 100 |\n")
    (tmp_path / "figures").mkdir()
    (tmp_path / "visible").mkdir()  # a further geometry's report: its pictures come too
    (tmp_path / "visible" / "results.md").write_text("| defender |\n| --- |\n")
    (tmp_path / "checkpoints").mkdir()  # no report there: nothing of it is shown
    for path in (tmp_path / "episode.png", tmp_path / "figures" / "asr_iterations.png",
                 tmp_path / "visible" / "view_map.png", tmp_path / "checkpoints" / "stray.png"):
        Image.new("RGB", (4, 3), (200, 10, 10)).save(path)
    return tmp_path


def test_the_html_report_holds_every_table_and_picture_on_one_page(report_folder):
    """From a report's results.md and PNGs: every heading and table cell (escaped) and every
    picture, embedded, so the page needs no other file. Parsed back with the standard library's
    HTML parser."""
    import base64
    from html.parser import HTMLParser

    from reinead.eval.html import write_html_report

    tmp_path = report_folder

    class Page(HTMLParser):
        def __init__(self):
            super().__init__()
            self.cells, self.headings, self.images, self.paragraphs, self.where = [], [], [], [], None

        def handle_starttag(self, tag, attrs):
            self.where = tag
            if tag == "img":
                self.images.append(dict(attrs))

        def handle_data(self, data):
            target = {"td": self.cells, "th": self.cells, "h1": self.headings, "h2": self.headings,
                      "p": self.paragraphs}.get(self.where)
            if target is not None and data.strip():
                target.append(data.strip())

    page = Page()
    page.feed(write_html_report(tmp_path, "reinead demo").read_text())
    assert page.headings == ["reinead demo", "Views of the region", "Pictures"]
    assert page.cells == ["defender", "Acc", "EoT", "undefended", "93.1", "80.6", "rein_ead", "91.7", "6.1 <x>",
                          "pitch", "yaw 0", "0", "100"]
    assert page.paragraphs == ["Some words on two lines."]
    assert [image["alt"] for image in page.images] == ["episode", "asr_iterations", "visible/view_map"]
    embedded = page.images[0]["src"].removeprefix("data:image/png;base64,")
    assert base64.b64decode(embedded) == (tmp_path / "episode.png").read_bytes()


@pytest.mark.skipif(shutil.which("chromium") is None, reason="no headless Chromium (Debian: apt-get install chromium)")
def test_the_html_report_shows_its_tables_and_pictures_in_headless_chromium(report_folder):
    """The page as a browser renders it: a copy with a script that, once the page has loaded,
    counts the tables and the pictures Chromium decoded (a picture that failed has no natural
    width), read back from the DOM Chromium dumps."""
    from reinead.eval.html import write_html_report

    page = write_html_report(report_folder, "reinead demo").read_text()
    probe = ("<script>window.addEventListener('load', () => { const shown = [...document.images]"
             ".filter(i => i.complete && i.naturalWidth > 0).length; document.body.insertAdjacentHTML('beforeend',"
             " `<div id=probe>${document.querySelectorAll('table').length} ${shown}</div>`); });</script>")
    checked = report_folder / "checked.html"
    checked.write_text(page.replace("</body>", probe + "</body>"))
    dom = subprocess.run(["chromium", "--headless", "--no-sandbox", "--disable-gpu", "--virtual-time-budget=5000",
                          "--dump-dom", checked.as_uri()], capture_output=True, text=True, timeout=120).stdout
    assert '<div id="probe">2 3</div>' in dom, dom[-500:]
