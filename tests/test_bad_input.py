"""Bad input, corrupt files and faults, as a careless or hostile user makes them.

Every CLI case runs the command line's entry point (six of them also as a shell runs it, in a
subprocess) and must give exit status 2, one line on stderr that names the problem, no
traceback, and leave nothing behind in its output folder.
The API cases must raise `ConfigError` naming the problem. The repairs (a torn log line, a
damaged partial checkpoint) must warn and go on.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from reinead.config import apply_overrides
from reinead.errors import ConfigError


def reinead(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "reinead", *args], capture_output=True, text=True, cwd=cwd,
                          timeout=300)


def write_inputs(folder: Path) -> None:
    """The files the cases point at: bad YAML, a folder, a file in the way, broken checkpoints."""
    (folder / "bad.yaml").write_text("online:\n  iterations: [1\n")
    (folder / "figure.yaml").write_text("figure_attack: bogus\n")
    (folder / "latin1.yaml").write_bytes(b"seed: 1 # caf\xe9\n")
    (folder / "folder").mkdir()
    (folder / "sheet.png").mkdir()
    (folder / "file").write_text("in the way\n")
    (folder / "random.pt").write_bytes(np.random.default_rng(0).bytes(300))
    (folder / "empty.pt").write_bytes(b"")
    torch.save(torch.zeros(3), folder / "tensor.pt")
    torch.save({"config": {}, "state": {}}, folder / "foreign.pt")
    good = folder / "good.pt"
    torch.save({"config": {}}, good)
    (folder / "truncated.pt").write_bytes(good.read_bytes()[: len(good.read_bytes()) // 2])


TRAIN = ("train", "--preset", "tiny", "--out", "out")
DEMO = ("demo", "--preset", "tiny", "--out", "out")
EVALUATE = ("evaluate", "--preset", "tiny", "--out", "out")
ATTACK = ("attack", "--attack", "pgd", "--out", "out", "--defender")
CASES = [
    # types and ranges of every section, checked before anything runs
    ((*TRAIN, "--set", "offline.iterations=-5"), "offline.iterations must be at least 0"),
    ((*TRAIN, "--set", "online.iterations=-1"), "online.iterations must be at least 0"),
    ((*TRAIN, "--set", "offline.lr=-1"), "offline.lr must be positive"),
    ((*TRAIN, "--set", "offline.batch=0"), "offline.batch must be at least 1"),
    ((*TRAIN, "--set", "online.gamma=1.5"), "online.gamma must lie in [0, 1]"),
    ((*TRAIN, "--set", "online.minibatches=100"), "online.minibatches (100) cannot exceed online.batch"),
    ((*TRAIN, "--set", "online.reward=bogus"), "unknown online.reward 'bogus'"),
    ((*TRAIN, "--set", "backbone.epochs=0"), "backbone.epochs must be at least 1"),
    ((*TRAIN, "--set", "oapa.steps=0"), "oapa.steps must be at least 1"),
    ((*TRAIN, "--set", "oapa.attack=cw"), "unknown oapa.attack 'cw'"),
    ((*TRAIN, "--set", "seed=abc"), "seed must be an integer, got 'abc'"),
    ((*TRAIN, "--set", "cache_capacity=0"), "cache_capacity must be at least 1"),
    ((*TRAIN, "--set", "seed=true"), "seed must be an integer, got True"),
    ((*TRAIN, "--set", "world.patch_fraction=abc"), "world.patch_fraction must be a number, got 'abc'"),
    ((*TRAIN, "--set", "dynamics.yaw_range=[1]"), "dynamics.yaw_range must be a list of 2 values"),
    ((*TRAIN, "--set", "dynamics.yaw_range=[\"a\", 3]"), "dynamics.yaw_range[0] must be a number"),
    ((*DEMO, "--set", "further_geometries=visible"), "further_geometries must be a list, got 'visible'"),
    ((*DEMO, "--set", "attacks={\"bogus\": {}}"), "unknown attack 'bogus'"),
    ((*DEMO, "--set", "attacks={\"mim\": 3}"), "attacks.mim must be a mapping of parameters"),
    ((*DEMO, "--set", "attacks={\"mim\": {\"steps\": \"many\"}}"), "attack mim.steps must be an integer"),
    ((*DEMO, "--set", "test_limit=0"), "test_limit must be at least 1"),
    ((*TRAIN, "--set", "test_limit=3"), "has no field test_limit"),  # how the demo judges, not training
    ((*TRAIN, "--set", "offlin.iterations=3"), "has no field offlin"),
    ((*TRAIN, "--set", "noequals"), "is not of the form key=value"),
    ((*EVALUATE, "--set", "attacks={\"bogus\": {}}"), "unknown attack 'bogus'"),
    ((*EVALUATE, "--set", "test_limit=0"), "test_limit must be at least 1"),
    ((*EVALUATE, "--config", "figure.yaml"), "figure_attack 'bogus' must be one of the attacks run"),
    (("attack", "--attack", "pgd", "--defender", "good.pt", "--set", "steps=abc", "--out", "out"),
     "attack pgd.steps must be an integer, got 'abc'"),
    # configuration files
    ((*TRAIN, "--config", "bad.yaml"), "is not valid YAML at line 3"),
    ((*TRAIN, "--config", "folder"), "is a folder, not a file"),
    ((*TRAIN, "--config", "missing.yaml"), "does not exist"),
    # checkpoints: missing, empty, random bytes, truncated, of another kind, foreign
    ((*ATTACK, "missing.pt"), "no defender checkpoint at missing.pt"),
    ((*ATTACK, "empty.pt"), "empty.pt is not a torch checkpoint"),
    ((*ATTACK, "random.pt"), "random.pt is not a torch checkpoint"),
    ((*ATTACK, "truncated.pt"), "truncated.pt is not a torch checkpoint"),
    ((*ATTACK, "tensor.pt"), "tensor.pt is not a defender checkpoint of reinead"),
    ((*ATTACK, "foreign.pt"), "foreign.pt needs the backbone checkpoint beside it"),
    # the file system
    (("train", "--preset", "tiny", "--out", "file"), "--out file is a file, not a folder"),
    (("train", "--preset", "tiny", "--out", "file/run"), "--out file/run lies under file, which is a file"),
    (("evaluate", "--preset", "tiny", "--out", "file"), "--out file is a file, not a folder"),
    (("demo", "--preset", "tiny", "--out", "file"), "--out file is a file, not a folder"),
    (("attack", "--attack", "pgd", "--defender", "good.pt", "--out", "file"), "--out file is a file"),
    (("render", "--out", "sheet.png"), "cannot write sheet.png: it is a folder"),
    # devices
    (("demo", "--preset", "tiny", "--out", "out", "--device", "mps"), "device 'mps' is not supported"),
    (("demo", "--preset", "tiny", "--out", "out", "--device", "gpu0"), "unknown device 'gpu0'"),
]


def check_refusal(returncode: int, stderr: str, message: str, folder: Path, before: list[str]) -> None:
    lines = stderr.strip().splitlines()
    assert returncode == 2, stderr[-2000:]
    assert len(lines) == 1 and message in lines[0] and "Traceback" not in stderr, stderr[-2000:]
    assert sorted(path.name for path in folder.iterdir()) == before  # nothing written, not even a folder
    assert (folder / "file").read_text() == "in the way\n"


@pytest.mark.parametrize(("args", "message"), CASES, ids=[" ".join(args[-2:]) for args, _ in CASES])
def test_bad_input_is_one_line_exit_2_and_leaves_nothing(tmp_path, monkeypatch, capsys, args, message):
    """Through the CLI's entry point in this process (the same code a shell runs, without paying
    for a Python start per case); `test_the_real_command_refuses_too` runs some as a shell would."""
    from reinead.cli import main

    write_inputs(tmp_path)
    before = sorted(path.name for path in tmp_path.iterdir())
    monkeypatch.chdir(tmp_path)
    returncode = main(list(args))
    check_refusal(returncode, capsys.readouterr().err, message, tmp_path, before)


@pytest.mark.parametrize("case", [0, 10, 26, 31, 37, 42])
def test_the_real_command_refuses_too(tmp_path, case):
    args, message = CASES[case]
    write_inputs(tmp_path)
    before = sorted(path.name for path in tmp_path.iterdir())
    result = reinead(*args, cwd=tmp_path)
    check_refusal(result.returncode, result.stderr, message, tmp_path, before)


def test_overrides_that_only_work_together_may_be_given_together():
    """An attack set and the figure attack it must contain, both from --set: checked once, together."""
    from reinead.eval.evaluate_config import EvaluateConfig, evaluate_preset

    config = apply_overrides(EvaluateConfig, evaluate_preset("tiny"),
                             ["attacks={\"mim\": {\"steps\": 1}}", "figure_attack=mim"])
    assert list(config.attacks) == ["mim"] and config.figure_attack == "mim"
    with pytest.raises(ConfigError, match="sets a field inside"):
        apply_overrides(EvaluateConfig, config, ["run=3", "run.seed=4"])


def test_the_api_refuses_what_it_cannot_honour():
    from reinead.env import EmbodiedEnv, EmbodiedVectorEnv
    from reinead.world.world import World, WorldConfig

    world = World(WorldConfig(classes=("mug", "car"), train_instances=1, test_instances=1, image_size=32))
    env = EmbodiedEnv(world)
    env.reset(seed=0)
    for action, message in (([float("nan"), 0.0], "must be finite"), ([1.0, 2.0, 3.0], "must hold 1 x 2 values"),
                            (["left", 0], "must be numbers")):
        with pytest.raises(ConfigError, match=message):
            env.step(np.array(action) if message != "must be numbers" else action)
    with pytest.raises(ConfigError, match=r"reset state .* must be finite"):
        env.reset(options={"state": [float("inf"), 0.0]})
    vector = EmbodiedVectorEnv(2, world)
    vector.reset(seed=0)
    with pytest.raises(ConfigError, match="must hold 2 x 2 values"):
        vector.step(np.zeros((3, 2)))
    scene = world.scene("train", 0)
    for texture, message in ((torch.full((3, 8, 8), float("nan")), "NaN or infinite"),
                             (torch.full((3, 8, 8), 5.0), r"must lie in \[0, 1\], got values in \[5, 5\]"),
                             (torch.zeros(3, 8, 8, dtype=torch.uint8), "must be a float tensor")):
        with pytest.raises(ConfigError, match=message):
            world.render([scene], np.zeros((1, 2)), texture)
    with pytest.raises(ConfigError, match="nothing to render"):
        world.render([], np.zeros((0, 2)))
    with pytest.raises(ConfigError, match="camera states must be finite"):
        world.render([scene], np.array([[float("nan"), 0.0]]), torch.rand(3, 8, 8))


def test_results_are_written_with_the_users_umask(tmp_path):
    from reinead.io import write_json

    old = os.umask(0o022)
    try:
        path = write_json(tmp_path / "results.json", {"a": 1})
    finally:
        os.umask(old)
    assert path.stat().st_mode & 0o777 == 0o644  # not mkstemp's 0600


def test_a_damaged_partial_checkpoint_restarts_its_phase_with_a_warning(tmp_path, capsys):
    from reinead.train.artefacts import Artefacts
    from reinead.train.checkpoint import Resumable, resume_state

    (tmp_path / "offline_partial.pt").write_bytes(b"PK\x03\x04 not really a zip")
    model = torch.nn.Linear(2, 2)
    start = resume_state(Resumable(Artefacts(tmp_path), "offline_partial"), model,
                         torch.optim.SGD(model.parameters(), lr=0.1), np.random.default_rng(0), torch.Generator())
    assert start == 0 and "the phase starts again from its first iteration" in capsys.readouterr().err


def test_metrics_are_cut_back_to_the_checkpoints(tmp_path, capsys):
    """A finished stage keeps its lines, a phase with a partial checkpoint after 3 iterations its
    first 3, a phase with nothing saved none, and a torn last line goes with a warning."""
    from reinead.train.checkpoint import PARTIAL_KEYS
    from reinead.train.run_config import RunConfig
    from reinead.train.stage_checkpoints import Checkpoints
    from reinead.train.stages import trim_metrics

    checkpoints = Checkpoints(tmp_path / "checkpoints", RunConfig())
    checkpoints.store.folder.mkdir()
    torch.save({}, checkpoints.path("backbone"))
    torch.save({key: 3 if key == "iteration" else {} for key in PARTIAL_KEYS}, checkpoints.path("offline_partial"))
    lines = [{"phase": "backbone", "epoch": 0}, *({"phase": "offline", "iteration": i} for i in range(5)),
             {"phase": "online", "iteration": 0}]
    metrics = tmp_path / "metrics.jsonl"
    metrics.write_text("".join(json.dumps(line) + "\n" for line in lines) + '{"phase": "onl')
    trim_metrics(metrics, checkpoints)
    kept = [json.loads(line) for line in metrics.read_text().splitlines()]
    assert kept == lines[:4]  # the backbone's line, offline iterations 0, 1 and 2
    assert "line 8 is torn" in capsys.readouterr().err


def test_a_nan_stops_the_phase_in_one_line_before_the_step(trained_run):
    """A NaN in the defender's parameters makes the loss NaN: the offline phase stops at that
    iteration, naming it, and the optimiser never steps on it."""
    import copy

    from reinead.errors import TrainingError
    from reinead.train.offline import OfflineConfig, train_offline

    trained, defenses = trained_run
    defender = copy.deepcopy(trained.defender)
    poisoned = defender.perception_parameters()[0]
    with torch.no_grad():
        poisoned.view(-1)[0] = float("nan")
    others = [p.clone() for p in defender.perception_parameters()[1:]]
    with pytest.raises(TrainingError, match=r"the offline phase met a NaN or an infinity .* at iteration 0"):
        train_offline(trained.world, trained.backbone, defender, trained.task, None, defenses["rein_ead"].dynamics, 2,
                      OfflineConfig(iterations=3, batch=4), np.random.default_rng(0), torch.Generator())
    assert all(torch.equal(a, b) for a, b in zip(others, defender.perception_parameters()[1:], strict=True))
