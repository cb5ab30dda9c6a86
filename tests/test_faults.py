"""Faults: a training and an evaluation killed (SIGKILL) at several points, then resumed, end exactly
where an uninterrupted run ends, with no log line twice."""

from __future__ import annotations

import json
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from conftest import TINY_EVALUATION

TRAIN = ("train", "--preset", "tiny", "--set", "world.image_size=32", "--set", "online.iterations=10")
"""Partial checkpoints every 4 offline (of 20) and every 2 online (of 10) iterations."""


def command(*args: str) -> list[str]:
    return [sys.executable, "-m", "reinead", *args]


def run(*args: str, cwd: Path) -> None:
    result = subprocess.run(command(*args), capture_output=True, text=True, cwd=cwd, timeout=600)
    assert result.returncode == 0, result.stderr[-2000:]


def kill_when(args: tuple[str, ...], cwd: Path, ready) -> None:
    """Start the command and SIGKILL it as soon as `ready()` holds (it must hold before the end)."""
    process = subprocess.Popen(command(*args), cwd=cwd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        while not ready():
            assert process.poll() is None, "the run ended before the kill point"
            time.sleep(0.02)
        process.send_signal(signal.SIGKILL)
    finally:
        process.wait()


def states(folder: Path) -> dict[str, torch.Tensor]:
    return torch.load(folder / "checkpoints" / "defender_online.pt", weights_only=True)["state"]


def metrics(folder: Path) -> list[dict]:
    return [json.loads(line) for line in (folder / "metrics.jsonl").read_text().splitlines()]


def copy(source: Path, target: Path, names: tuple[str, ...]) -> None:
    """The files `names` (paths under the folders) of one run's folder into another's."""
    for name in names:
        (target / name).parent.mkdir(parents=True, exist_ok=True)
        if (source / name).is_dir():
            shutil.copytree(source / name, target / name)
        else:
            shutil.copy2(source / name, target / name)


@pytest.fixture(scope="module")
def whole_training(tmp_path_factory) -> Path:
    """The uninterrupted training, once for both kill points."""
    folder = tmp_path_factory.mktemp("faults")
    run(*TRAIN, "--out", "whole", cwd=folder)
    return folder / "whole"


@pytest.mark.slow
@pytest.mark.parametrize(("phase", "iteration"), [("offline", 5), ("online", 3)])
def test_a_killed_training_resumes_to_the_uninterrupted_run(tmp_path, whole_training, phase, iteration):
    """Killed once the phase has logged an iteration beyond its last partial checkpoint (so the
    resumed run repeats it), the run resumes to the uninterrupted run's defender and log. It
    starts from the uninterrupted run's backbone and bank and its whole log, which the killed run
    cuts back to those two stages (`trim_metrics`) before it trains the phases."""
    copy(whole_training, tmp_path / "killed", ("checkpoints/backbone.pt", "checkpoints/patch_bank.pt",
                                              "metrics.jsonl"))
    log = tmp_path / "killed" / "metrics.jsonl"

    def past_the_checkpoint() -> bool:
        return log.is_file() and any(line.get("phase") == phase and line.get("iteration") == iteration
                                     for line in map(json.loads, log.read_text().splitlines()[:-1]))

    kill_when((*TRAIN, "--out", "killed", "--resume"), tmp_path, past_the_checkpoint)
    assert not (tmp_path / "killed" / "checkpoints" / "defender_online.pt").exists()  # killed mid-way
    run(*TRAIN, "--out", "killed", "--resume", cwd=tmp_path)
    whole, resumed = states(whole_training), states(tmp_path / "killed")
    assert all(torch.equal(whole[name], resumed[name]) for name in whole)  # bit-identical on the CPU
    assert metrics(tmp_path / "killed") == metrics(whole_training)  # every line once, the same lines


@pytest.mark.slow
@pytest.mark.parametrize(("cells", "count"), [("grid/cells.jsonl", 8), ("sweeps/shape/star/cells.jsonl", 1)])
def test_a_killed_evaluation_resumes_to_the_uninterrupted_one(tmp_path, tiny_evaluation, cells, count):
    """Killed mid-grid, or in the sweeps once the size sweep is done and the shape sweep has begun,
    after the uninterrupted evaluation's trained defenders were copied in (the kill point lies
    after the training), the evaluation resumes to the same figures, each cell once."""
    copy(tiny_evaluation, tmp_path / "killed", ("checkpoints",))
    log = tmp_path / "killed" / cells

    def some_cells() -> bool:
        return log.is_file() and len(log.read_text().splitlines()) >= count

    kill_when((*TINY_EVALUATION, "--out", "killed"), tmp_path, some_cells)
    assert not (tmp_path / "killed" / "results.json").exists()  # killed mid-way
    run(*TINY_EVALUATION, "--out", "killed", "--resume", cwd=tmp_path)
    whole, resumed = (json.loads((folder / "results.json").read_text())
                      for folder in (tiny_evaluation, tmp_path / "killed"))
    for name, figures in whole["defenders"].items():
        assert resumed["defenders"][name]["asr"] == figures["asr"]
        assert resumed["defenders"][name]["clean_accuracy"] == figures["clean_accuracy"]
    assert resumed["sweeps"] == whole["sweeps"]
    for path in (tmp_path / "killed").glob("**/cells.jsonl"):
        lines = path.read_text().splitlines()
        assert len({(json.loads(line)["defense"], json.loads(line)["attack"]) for line in lines}) == len(lines)
