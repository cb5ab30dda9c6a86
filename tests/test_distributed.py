"""Two gloo processes on this machine: the parameters stay identical across ranks after the
updates, rank 0 alone writes the checkpoints, and the gathered evaluation equals a single
process's on the same trained model; a rank whose share of the work ends long before another's
waits for it, and the ranks claim the units of work as they become free."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import torch

WORKER = Path(__file__).with_name("distributed_worker.py")
LATE_WORKER = Path(__file__).with_name("late_rank_worker.py")
CLAIM_WORKER = Path(__file__).with_name("claim_worker.py")
ALONE_WORKER = Path(__file__).with_name("alone_worker.py")


def launch(processes: int, *arguments: object, worker: Path = WORKER) -> subprocess.CompletedProcess:
    command = [sys.executable, "-m", "torch.distributed.run", "--standalone", f"--nproc_per_node={processes}",
               str(worker), *map(str, arguments)]
    return subprocess.run(command, capture_output=True, text=True, timeout=600)


@pytest.mark.slow
def test_the_group_waits_for_a_late_rank_up_to_its_timeout():
    late = 6.0  # seconds; the commands' group (GROUP_TIMEOUT) waits hours, as the evaluation grid needs
    short = launch(2, late, 2, worker=LATE_WORKER)
    assert short.returncode != 0 and "Timed out" in short.stderr
    result = launch(2, late, worker=LATE_WORKER)
    assert result.returncode == 0, result.stderr[-3000:]


@pytest.mark.slow
def test_work_rank_0_runs_alone_is_a_single_process_run(tmp_path):
    """Inside `on_main` the helpers see one process: the batch is not shared out and no collective
    waits for ranks that take no part (before, rank 0's gradient all-reduce met rank 1's barrier)."""
    result = launch(2, tmp_path, worker=ALONE_WORKER)
    assert result.returncode == 0, result.stderr[-3000:]
    seen = json.loads((tmp_path / "alone.json").read_text())
    assert seen == {"ranks": [0, 1], "share": 8, "gathered": [0], "grad": 8.0}


@pytest.mark.slow
def test_a_rank_held_up_by_its_item_leaves_the_others_to_the_free_rank(tmp_path):
    result = launch(2, tmp_path, 12, 4.0, worker=CLAIM_WORKER)
    assert result.returncode == 0, result.stderr[-3000:]
    claims = [json.loads((tmp_path / f"claims-rank-{r}.json").read_text()) for r in (0, 1)]
    for round_ in (0, 1):
        taken = [claims[0][round_], claims[1][round_]]
        assert sorted(taken[0] + taken[1]) == list(range(12))  # each item once, none lost
    held = 0 if 0 in claims[0][0] else 1
    assert claims[held][0] == [0]  # dealt out in turn it would have held 0, 2, 4, ...
    assert claims[1 - held][0] == list(range(1, 12))


@pytest.mark.slow
def test_two_processes_train_in_step_and_gather_the_single_process_report(tmp_path):
    two = tmp_path / "two"
    result = launch(2, two)
    assert result.returncode == 0, result.stderr[-3000:]
    rank0, rank1 = (torch.load(two / f"parameters-rank-{r}.pt") for r in (0, 1))
    assert torch.equal(rank0, rank1)
    assert (two / "run" / "checkpoints" / "defender_online.pt").is_file()
    saved = torch.load(two / "run" / "checkpoints" / "defender_online.pt", weights_only=True)
    assert len(saved["rng"]) == 2 and saved["rng"][0] != saved["rng"][1]  # each rank drew its own episodes
    assert (two / "grid" / "cells.jsonl").is_file() and (two / "grid" / "cells-rank-1.jsonl").is_file()

    one = tmp_path / "one"
    one.mkdir()
    shutil.copytree(two / "run", one / "run")  # the same trained model, evaluated by one process
    result = launch(1, one)
    assert result.returncode == 0, result.stderr[-3000:]
    assert json.loads((one / "results.json").read_text()) == json.loads((two / "results.json").read_text())
