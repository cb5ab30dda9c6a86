"""Run by `test_distributed.py` under torchrun: rank 0 trains a linear model alone inside `on_main`
(its batch unshared, its gradients averaged over itself alone, a gather and a barrier of its own),
as EAD's and the sided variant's training run there; OUT/alone.json records what it saw."""

import json
import sys
from datetime import timedelta
from pathlib import Path

import torch

from reinead.distributed import average_gradients, barrier, gather, init_from_environment, leave, on_main, ranks, share


def train_alone() -> dict:
    model = torch.nn.Linear(3, 1)
    model(torch.ones(share(8), 3)).sum().backward()
    average_gradients(model.parameters())
    barrier()
    return {"ranks": [ranks().rank, ranks().size], "share": share(8), "gathered": gather([ranks().rank]),
            "grad": model.bias.grad.item()}


def main(out: Path) -> None:
    me = init_from_environment("cpu", timeout=timedelta(seconds=30))  # a collective that waits fails soon
    seen = on_main(train_alone)
    if me.main:
        (out / "alone.json").write_text(json.dumps(seen))
    assert (ranks().size, share(8)) == (2, 4)  # the run's ranks again after it
    leave()


if __name__ == "__main__":
    main(Path(sys.argv[1]))
