"""Several processes, one run: torch.distributed as it is (torchrun; gloo on CPU, nccl on GPU).

`torchrun --nproc_per_node=N -m reinead train ...` starts N processes that each hold the whole
model. In the training phases every rank rolls out its share of the episodes with its own
random draws, and the gradients are averaged across ranks (one all-reduce of a flat buffer)
before each optimiser step, so the parameters stay identical. Rank 0 alone writes checkpoints,
metrics and reports; the others wait for it where they need its files. The evaluation grid is
split into units of work (a defender clean, an attack shared by all defenders, or an attack on
one defender) that each rank takes in order as it becomes free (`claimed`), and the finished
cells are gathered on every rank. What rank 0 makes alone (`on_main`: a baseline's model, EAD's
and the sided variant's training) it makes as a single process would, the others waiting.

With one process (no torchrun), nothing here communicates and every helper is a no-op.
"""

from __future__ import annotations

import contextvars
import itertools
import os
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from datetime import timedelta
from typing import TypeVar

import torch
import torch.distributed as dist

T = TypeVar("T")

# How long a rank waits for the others in a collective. The evaluation grid's ranks meet only when
# every unit of work is done, and the last unit of one rank can run long after the other's last on
# the CPU (a query attack on PAD alone ran 30 minutes in the standard benchmark); under gloo's
# 30-minute default the waiting rank's collective would raise and end the run. A rank that dies
# does not leave the others waiting this long: torchrun stops the whole group when one fails.
GROUP_TIMEOUT = timedelta(hours=24)

# Set while rank 0 runs work of its own (`on_main`): the others take no part in it, so inside it the
# run is one process and no helper communicates.
_ALONE = contextvars.ContextVar("reinead_alone", default=False)

# Numbers the calls of `claimed`, which every rank makes in the same order, so that each call's
# claims have keys of their own in the group's store.
_CLAIMS = itertools.count()


@dataclass(frozen=True)
class Ranks:
    """This process's place in the run."""

    rank: int = 0
    size: int = 1

    @property
    def main(self) -> bool:
        """Whether this process writes the run's files."""
        return self.rank == 0


def ranks() -> Ranks:
    """The current run's ranks (one process when torch.distributed is not initialised, and inside
    work that rank 0 runs alone, `on_main`)."""
    if not _ALONE.get() and dist.is_available() and dist.is_initialized():
        return Ranks(dist.get_rank(), dist.get_world_size())
    return Ranks()


def init_from_environment(device: str = "cpu", timeout: timedelta = GROUP_TIMEOUT) -> Ranks:
    """Join the process group torchrun describes in the environment (WORLD_SIZE > 1), with gloo
    on the CPU and nccl on CUDA, its collectives waiting up to `timeout` for a late rank; without
    it, stay a single process."""
    if int(os.environ.get("WORLD_SIZE", "1")) > 1 and not dist.is_initialized():
        cuda = torch.device(device).type == "cuda"
        dist.init_process_group("nccl" if cuda else "gloo", timeout=timeout)
        if cuda:
            torch.cuda.set_device(int(os.environ.get("LOCAL_RANK", "0")))
    return ranks()


def leave(finished: bool = True) -> None:
    """Leave the process group at the end of a command (nothing to do for a single process). After
    a command that `finished`, every rank waits for the others first: a rank that tore its gloo
    group down while another still sent on it was aborted once ("terminate called without an
    active exception"). After an error it leaves at once (the others may never come)."""
    if dist.is_available() and dist.is_initialized():
        if finished:
            dist.barrier()
        dist.destroy_process_group()


def device_for(device: str) -> str:
    """`cuda` means this process's own GPU under torchrun (LOCAL_RANK); other devices are kept."""
    if device == "cuda" and ranks().size > 1:
        return f"cuda:{os.environ.get('LOCAL_RANK', '0')}"
    return device


def average_gradients(parameters: Iterable[torch.nn.Parameter]) -> None:
    """Replace each gradient by its mean over the ranks (before the optimiser step)."""
    if ranks().size == 1:
        return
    parameters = list(parameters)
    for p in parameters:
        if p.grad is None:  # unused on this rank: every rank must send the same buffer
            p.grad = torch.zeros_like(p)
    grads = [p.grad for p in parameters]
    flat = torch.cat([g.reshape(-1) for g in grads])
    dist.all_reduce(flat)
    flat /= ranks().size
    offset = 0
    for g in grads:
        g.copy_(flat[offset:offset + g.numel()].view_as(g))
        offset += g.numel()


def barrier() -> None:
    if ranks().size > 1:
        dist.barrier()


def on_main(work: Callable[[], T]) -> T | None:
    """Run `work` on rank 0 only, as one process (its episodes unshared, its gradients its own: the
    other ranks take no part, so a collective inside would wait for them forever), then let every
    rank go on once it is done."""
    result = None
    if ranks().main:
        alone = _ALONE.set(True)
        try:
            result = work()
        finally:
            _ALONE.reset(alone)
    barrier()
    return result


def gather(items: list[T]) -> list[T]:
    """Every rank's items, concatenated in rank order, on every rank."""
    if ranks().size == 1:
        return list(items)
    parts: list[list[T] | None] = [None] * ranks().size
    dist.all_gather_object(parts, items)
    return [item for part in parts for item in part]


def claimed(items: Iterable[T]) -> Iterator[T]:
    """The items this rank takes: every rank goes through all of them in order and takes each one
    that no rank took before it (the first to count it in the group's key-value store, the one
    torchrun's rendezvous made), so each item goes to exactly one rank and a rank that is free
    takes the next one. Dealt out in turn instead, one rank's share of the evaluation grid ended
    long before the other's when a few units (a query attack on PAD: 30 minutes) outlast the rest.
    Every rank must call it as often and in the same order (the calls are numbered)."""
    call = next(_CLAIMS)
    if ranks().size == 1:
        yield from items
        return
    store = dist.distributed_c10d._get_default_store()  # the group's own store: no port of our own
    for index, item in enumerate(items):
        if store.add(f"reinead/claimed/{call}/{index}", 1) == 1:
            yield item


def share(count: int) -> int:
    """This rank's share of `count` items (the first ranks take one more when it does not divide)."""
    r = ranks()
    return count // r.size + (1 if r.rank < count % r.size else 0)
