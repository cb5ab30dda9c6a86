"""`reinead evaluate`'s configuration: `EvaluateConfig` (the run, the baselines' training, the
defenders, attacks and sweeps), its presets (YAML files in `presets/evaluate`) and how a user's
file and overrides go on top.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field, replace
from pathlib import Path

from reinead.attacks import check_attacks
from reinead.attacks.presets import QUICK
from reinead.config import apply_overrides, from_dict, load_preset, load_yaml
from reinead.defenses.registry import DEFENSES, check_defenses
from reinead.errors import ConfigError, check_at_least
from reinead.eval.tasks import task_evaluation
from reinead.train.baselines import BaselinesConfig
from reinead.train.run_config import RunConfig
from reinead.train.run_config import for_task as for_run_task
from reinead.train.run_config import preset as run_preset
from reinead.world.patch import SHAPES


@dataclass(frozen=True)
class EvaluateConfig:
    """Everything `reinead evaluate` runs.

    Attributes:
        run: the Rein-EAD run (world, training stages); the quick preset is the demo's.
        baselines: the passive baselines' training.
        defenders: which of `defenses.registry.DEFENSES` to evaluate, in the table's order.
        attacks: registry name -> parameters (the class defaults are the paper's settings).
        test_limit: held-out scenes evaluated, spread over the classes (None: all).
        seeds: seeds of the randomness of stochastic defenders (random movement).
        kind: "benchmark" (every defender, the tables and figures) or "ablation" (the variants
            of `reinead.eval.ablation`, which ignore `baselines`, `defenders` and the sweeps).
        figure_attack: the attack of the size, shape and iteration sweeps and the figures.
        patch_fractions: patch sizes of the size sweep (shares of the front-view box).
        patch_shapes: patch shapes of the shape sweep.
        iterations: attack iterations of the iteration sweep.
    """

    run: RunConfig = field(default_factory=lambda: run_preset("demo"))
    baselines: BaselinesConfig = field(default_factory=BaselinesConfig)
    defenders: tuple[str, ...] = tuple(DEFENSES)
    attacks: dict = field(default_factory=lambda: {name: dict(params) for name, params in QUICK.items()})
    test_limit: int | None = 36
    seeds: int = 3
    kind: str = "benchmark"
    figure_attack: str = "eot"
    patch_fractions: tuple[float, ...] = (0.1, 0.2, 0.3)
    patch_shapes: tuple[str, ...] = SHAPES
    iterations: tuple[int, ...] = (5, 10, 20, 40)

    def __post_init__(self) -> None:
        check_attacks(self.attacks)
        if self.test_limit is not None:
            check_at_least(1, test_limit=self.test_limit)
        check_defenses(self.defenders)
        if self.figure_attack not in self.attacks:
            raise ConfigError(f"figure_attack {self.figure_attack!r} must be one of the attacks run")
        if self.kind not in ("benchmark", "ablation"):
            raise ConfigError(f"unknown evaluation kind {self.kind!r}; choose from benchmark, ablation")
        if self.seeds < 1:
            raise ConfigError(f"seeds must be at least 1, got {self.seeds}")
        if self.kind == "ablation" and self.run.task != "classification":
            raise ConfigError(f"the ablation preset is classification's; it does not run {self.run.task}")


PRESET_FOLDER = Path(__file__).parent / "presets" / "evaluate"
"""The evaluate presets, one YAML file each (`quick`, `standard`, `full`, `ablation`, `tiny`), every
setting that differs from `EvaluateConfig`'s defaults written beside the reason for it."""


def evaluate_config(data: dict, where: str, base: EvaluateConfig) -> EvaluateConfig:
    """`EvaluateConfig` sections of a YAML file (a preset's or the user's) on top of `base`; a `run`
    given as a name starts the run from that run preset (`train.run_config.preset`), with the
    settings of `base`'s task."""
    if isinstance(data.get("run"), str):
        run = for_run_task(run_preset(data["run"]), base.run.task)
        base, data = replace(base, run=run), {key: value for key, value in data.items() if key != "run"}
    return from_dict(EvaluateConfig, data, where, base)


@functools.cache
def evaluate_preset(name: str) -> EvaluateConfig:
    """The evaluate preset `name`: its file in `PRESET_FOLDER` on top of `EvaluateConfig`'s defaults."""
    return evaluate_config(load_preset(PRESET_FOLDER, name, "evaluate preset"), "", EvaluateConfig())


def for_task(config: EvaluateConfig, task: str) -> EvaluateConfig:
    """The evaluation of a task: its run's settings (`train.run_config.for_task`) and its attacks
    (`TaskEvaluation.budgets`)."""
    return replace(config, run=for_run_task(config.run, task), attacks=task_evaluation(task).budgets(config.attacks))


def load_evaluate_config(preset_name: str, path: Path | None, assignments: list[str],
                         task: str = "classification") -> EvaluateConfig:
    """An evaluate preset, then the task's settings (`for_task`), then a YAML file's sections on
    top, then `section.field=value` overrides (all together)."""
    config = for_task(evaluate_preset(preset_name), task)
    if path is not None:
        config = evaluate_config(load_yaml(path), str(path), config)
    return apply_overrides(EvaluateConfig, config, assignments)
