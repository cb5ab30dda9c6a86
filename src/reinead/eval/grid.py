"""The grid of an evaluation: which cells to fill, in what order, and where they are kept.

Attacks on the backbone or a surrogate (white-box and transfer: adversary-agnostic, as in the
paper) make one patch per scene that every defender then faces; query-based and adaptive
attacks are run against each defender in its own right. The adaptive attacks start, scene by
scene, from whichever of uniform noise and the shared attacks' patches raises the defender's
final loss most (`Grid.warm_start`), so they start from the patch that transferred best. The
cells are judged in `eval.cells` and scored in `eval.scoring`.

A stochastic defender (random movement) is judged with several seeds of its randomness, and
its figures are the mean and standard deviation over them. The grid of cells can live in a
folder: finished cells are appended to `cells.jsonl`, shared patches kept in
`patches/ATTACK.pt`, so a stopped evaluation resumes with the cells it had not finished.

Under torchrun the grid's units of work (a defender clean, an attack shared by all defenders,
an attack on one defender) go to whichever rank is free next (`distributed.claimed`), so the
ranks end together within one unit; each rank appends its cells to its own `cells-rank-R.jsonl`
(rank 0: `cells.jsonl`), and the cells are gathered on every rank.
Every unit draws from its own seeds, so the figures are those of a single process.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from dataclasses import asdict, replace
from pathlib import Path

import torch

from reinead.attacks import AttackResult, AttackTarget, create_attack
from reinead.attacks.base import AttackCost
from reinead.defenses.base import Defense
from reinead.distributed import barrier, claimed, gather, ranks
from reinead.errors import warn
from reinead.eval.cells import CLEAN, Cell, attack_target, cell_from_record, cell_record, convergence, judge
from reinead.eval.scenes import HeldOutScenes
from reinead.eval.scoring import DefenderResult, broken, summary
from reinead.eval.units import merge_followers
from reinead.io import load_checkpoint, write_atomically
from reinead.progress import progress
from reinead.train.surrogate import hand_surrogate
from reinead.world.world import World


class Grid:
    """The cells of an evaluation; with a folder, kept there and read back from it."""

    def __init__(self, folder: Path | None = None, log: Callable[[str], None] = print) -> None:
        self.folder, self.log = folder, log
        self.cells: dict[tuple[str, str], Cell] = {}
        self.shared: dict[str, AttackResult] = {}
        """The shared attacks' results by name: the warm starts of the adaptive attacks."""
        self.starts: dict[str, torch.Tensor] = {}
        """Each defender's warm start of its adaptive attacks (`warm_start`), by its name."""

    def load(self) -> None:
        """Read the finished cells back from the folder; every rank reads the same files (no rank
        writes between the two barriers), so they walk the same missing units."""
        barrier()
        for path in sorted(self.folder.glob("cells*.jsonl")) if self.folder is not None else ():
            for number, line in enumerate(path.read_text().splitlines(), 1):
                try:
                    cell = cell_from_record(json.loads(line)) if line.strip() else None
                except (json.JSONDecodeError, TypeError, KeyError):
                    warn(f"{path} line {number} is torn or foreign (a kill mid-write?): that cell runs again")
                    continue
                if cell is not None:
                    self.cells[cell.defense, cell.attack] = cell
        barrier()

    def add(self, cell: Cell) -> None:
        self.cells[cell.defense, cell.attack] = cell
        if self.folder is not None:
            self.folder.mkdir(parents=True, exist_ok=True)
            rank = ranks().rank
            with (self.folder / ("cells.jsonl" if rank == 0 else f"cells-rank-{rank}.jsonl")).open("a") as handle:
                handle.write(json.dumps(cell_record(cell)) + "\n")

    def _patch_file(self, name: str) -> Path | None:
        return None if self.folder is None else self.folder / "patches" / f"{name}.pt"

    def _saved(self, name: str) -> AttackResult | None:
        """The shared attack's result kept in the folder, if it is there."""
        path = self._patch_file(name)
        if path is None or not path.is_file():
            return None
        saved = load_checkpoint(path, "patch file", ("patches", "objective", "history", "cost"))
        return AttackResult(saved["patches"], saved["objective"], saved["history"], AttackCost(**saved["cost"]))

    def shared_patches(self, name: str, make: Callable[[], AttackResult]) -> AttackResult:
        """The patches of an attack every defender faces, made once (and kept in patches/NAME.pt)."""
        result = self._saved(name)
        if result is None:
            result = make()
            path = self._patch_file(name)
            if path is not None:
                write_atomically(path, lambda target: torch.save(
                    {"patches": result.patches, "objective": result.objective, "history": result.history,
                     "cost": asdict(result.cost)}, target))
        self.shared[name] = result
        return result

    def run(self, defenses: Sequence[Defense], attacks: dict[str, dict], data: HeldOutScenes, seed: int = 0,
            seeds: int = 1, size: int = 32) -> None:
        """Fill every missing cell: each defender clean, then under each attack (one patch per scene
        of `size` texels); a stochastic defender is judged with `seeds` seeds. Attacks shared by all
        defenders run once, first; the others then run against each defender, the adaptive ones
        warm-started from the shared patches (`warm_start`)."""
        self.load()
        built = {name: create_attack(name, **params) for name, params in attacks.items()}
        units = [[(d, CLEAN)] for d in defenses]
        for name, attack in built.items():
            units += self._units(attack, name, defenses)
        units = [[(d, a) for d, a in unit if (d.name, a) not in self.cells] for unit in units]
        units = merge_followers([unit for unit in units if unit], built)
        first = [u for u in units if u[0][1] == CLEAN or not built[u[0][1]].per_defense]
        then = [u for u in units if u not in first]
        done = []
        for phase in (first, then):  # the shared patches exist before the adaptive attacks warm-start from them
            if phase is then:
                self._gather_shared(built)
            for unit in claimed(progress(phase, "evaluation grid")):
                done += self._run_unit(unit, built, defenses[0], data, seed, seeds, size)
        for cell in gather(done):
            self.cells[cell.defense, cell.attack] = cell

    def _gather_shared(self, built: dict) -> None:
        """Every shared attack's result on every rank: those this rank made, those the others made
        (gathered), and those a finished run kept in the folder."""
        for name, result in gather(list(self.shared.items())):
            self.shared.setdefault(name, result)
        for name, attack in built.items():
            saved = None if attack.per_defense or name in self.shared else self._saved(name)
            if saved is not None:
                self.shared[name] = saved

    def warm_start(self, attack, target: AttackTarget, size: int) -> torch.Tensor | None:
        """Each scene's strongest start for the adaptive attacks on this defender: uniform noise or
        the patch of a shared (white-box or transfer) attack of the grid, whichever raises the
        defender's final loss most there (`AttackTarget.final_loss`, what a query reads); None for
        other attacks and when no shared attack ran. So an adaptive attack starts from the patch
        that transferred best, and a defender that masks its gradient from noise (a segmenter that
        spots noise at once) still meets it. The starts are rated once per defender, for all its
        adaptive attacks (rating them by each attack's own objective took 26 s a moving defender in
        the quick benchmark), from a copy of the attack's random source at its seed, so the
        attack's own draws and the figures do not depend on which attack ran first."""
        if attack.threat != "adaptive" or not self.shared:
            return None
        defender = target.defense.name
        if defender not in self.starts:
            rating = replace(target, generator=torch.Generator().manual_seed(target.generator.initial_seed()))
            noise = torch.rand(len(target.scenes), 3, size, size, generator=rating.generator)
            candidates = torch.stack([noise, *(self.shared[name].patches for name in sorted(self.shared))])
            values = torch.stack([rating.final_loss(candidate) for candidate in candidates])
            self.starts[defender] = candidates[values.argmax(0), torch.arange(len(target.scenes))]
        return self.starts[defender]

    @staticmethod
    def _units(attack, name: str, defenses: Sequence[Defense]) -> list[list[tuple[Defense, str]]]:
        """The attack's units of work: one for all the defenders (an attack on the backbone), one
        per defender (it queries the defended system), or, for an attack that drives the camera
        itself, one per perception model (`Defense.perception_key`), made on its first defender."""
        if not attack.per_defense:
            return [[(d, name) for d in defenses]]
        if not attack.drives_the_camera:
            return [[(d, name)] for d in defenses]
        groups: dict[object, list[tuple[Defense, str]]] = {}
        for defense in defenses:
            groups.setdefault(defense.perception_key, []).append((defense, name))
        return list(groups.values())

    def _run_unit(self, unit: list[tuple[Defense, str]], built: dict, first: Defense, data: HeldOutScenes, seed: int,
                  seeds: int, size: int) -> list[Cell]:
        """The cells of one unit of work: one defender clean, one attack on one defender (or on the
        first of the defenders that share its perception model, when the attack drives the camera),
        or one shared attack (made on the first defender of the grid, whose backbone they share) on
        all."""
        name = unit[0][1]
        result = None
        if name != CLEAN:
            attack = built[name]
            against = " = ".join(d.name if a == name else f"{d.name} ({a})" for d, a in unit) \
                if attack.per_defense else f"the {attack.threat} threat"
            result = self._attack(attack, name, unit[0][0] if attack.per_defense else first, against, data, seed,
                                  size)
        cells = []
        for defense, judged in unit:
            cells.append(judge(defense, data, None if result is None else result.patches, seed, seeds, judged,
                               result, name))
            self.add(cells[-1])
        return cells

    def _attack(self, attack, name: str, defense: Defense, against: str, data: HeldOutScenes, seed: int,
                size: int) -> AttackResult:
        def make() -> AttackResult:
            target = attack_target(defense, data, seed)
            result = hand_surrogate(attack, defense).run(target, size, self.warm_start(attack, target, size))
            self.log(convergence(name, against, result))
            return result

        return make() if attack.per_defense else self.shared_patches(name, make)

    def broken(self, name: str, attacks: Sequence[str]) -> torch.Tensor:
        """`scoring.broken` of this grid's cells."""
        return broken(self.cells, name, attacks)

    def summary(self, defenses: Sequence[str], attacks: Sequence[str]) -> dict[str, DefenderResult]:
        """`scoring.summary` of this grid's cells."""
        return summary(self.cells, defenses, attacks)


def evaluate(world: World, defenses: Sequence[Defense], attacks: dict[str, dict], data: HeldOutScenes,
             seed: int = 0, log: Callable[[str], None] = print, seeds: int = 1,
             folder: Path | None = None) -> dict[str, DefenderResult]:
    """Every defender clean and under every attack; `attacks` maps registry names to parameters.
    With a `folder`, finished cells are kept there and a second call only runs the missing ones."""
    grid = Grid(folder, log)
    grid.run(defenses, attacks, data, seed, seeds, world.config.patch_texture_size)
    return grid.summary([d.name for d in defenses], list(attacks))
