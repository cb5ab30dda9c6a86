"""`reinead evaluate`'s configuration: `EvaluateConfig` (the run, the baselines' training, the
defenders, attacks and sweeps), its presets (YAML files in `presets/evaluate`) and how a user's
file and overrides go on top.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

from reinead.attacks import check_attacks
from reinead.attacks.presets import QUICK
from reinead.config import apply_overrides, from_dict, load_preset, load_yaml
from reinead.defenses.registry import DEFENSES, check_defenses
from reinead.errors import ConfigError, check_at_least
from reinead.eval.cells import JUDGE_DRAWS
from reinead.eval.tasks import task_evaluation
from reinead.train.run_config import BaselinesConfig, RunConfig
from reinead.train.run_config import for_task as for_run_task
from reinead.train.run_config import preset as run_preset
from reinead.world.dynamics import with_geometry
from reinead.world.patch import SHAPES, check_fraction


@dataclass(frozen=True)
class EvaluateConfig:
    """Everything `reinead evaluate` and `reinead demo` run (the demo is a family of presets of
    this config, `eval.demo`).

    Attributes:
        run: the Rein-EAD run (world, training stages); the quick preset is the demo's.
        baselines: the passive baselines' training.
        defenders: which of `defenses.registry.DEFENSES` to evaluate, in the table's order.
        attacks: registry name -> parameters (the class defaults are the paper's settings).
        test_limit: held-out scenes evaluated, spread over the classes (None: all).
        seeds: judge draws of the randomness of each stochastic defender (at least 10 under the
            evaluation protocol: the tables give the expected and the worst-draw ASR).
        kind: "benchmark" (every defender, the tables and figures) or "ablation" (the variants
            of `reinead.pipeline.ablation`, which ignore `baselines`, `defenders` and the sweeps).
        figure_attack: the attack of the size, shape and iteration sweeps and the figures.
        patch_fractions: patch sizes of the size sweep (shares of the front-view box).
        patch_shapes: patch shapes of the shape sweep.
        iterations: attack iterations of the iteration sweep (no sweep runs where all three are
            empty).
        per_step_defenders: the defenders the accuracy-per-step figure draws (those evaluated).
        block_fractions: patch sizes of the report's further blocks, each the same defenders and
            attacks on held-out scenes wearing a patch of that share of the front-view box (the
            first block wears `run.world.patch_fraction`): tables, where the size sweep is a figure.
        block_limit: held-out scenes of each further block, spread over the classes (None:
            test_limit's).
        further_geometries: names of `world.dynamics.GEOMETRIES` also trained and judged (each a
            whole evaluation of its own in the sub-folder of its name, its table a section here),
            on the main run's backbone and OAPA bank (`RunConfig.pretraining_dynamics`).
    """

    run: RunConfig = field(default_factory=lambda: run_preset("demo"))
    baselines: BaselinesConfig = field(default_factory=BaselinesConfig)
    defenders: tuple[str, ...] = tuple(DEFENSES)
    attacks: dict = field(default_factory=lambda: {name: dict(params) for name, params in QUICK.items()})
    test_limit: int | None = 36
    seeds: int = JUDGE_DRAWS
    kind: str = "benchmark"
    figure_attack: str = "eot"
    patch_fractions: tuple[float, ...] = (0.1, 0.2, 0.3)
    patch_shapes: tuple[str, ...] = SHAPES
    iterations: tuple[int, ...] = (5, 10, 20, 40)
    per_step_defenders: tuple[str, ...] = ("undefended", "random_movement", "rein_ead")
    block_fractions: tuple[float, ...] = ()
    block_limit: int | None = None
    further_geometries: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        check_attacks(self.attacks)
        check_at_least(1, **{k: v for k, v in (("test_limit", self.test_limit), ("block_limit", self.block_limit))
                             if v is not None})
        check_defenses(self.defenders)
        check_defenses(self.per_step_defenders)
        for fraction in self.block_fractions:
            check_fraction(fraction)
        for name in self.further_geometries:
            with_geometry(self.run.dynamics, name)
        if self.sweeping and self.figure_attack not in self.attacks:
            raise ConfigError(f"figure_attack {self.figure_attack!r} must be one of the attacks run")
        if self.kind not in ("benchmark", "ablation"):
            raise ConfigError(f"unknown evaluation kind {self.kind!r}; choose from benchmark, ablation")
        if self.seeds < 1:
            raise ConfigError(f"seeds must be at least 1, got {self.seeds}")
        if self.kind == "ablation" and self.run.task != "classification":
            raise ConfigError(f"the ablation preset is classification's; it does not run {self.run.task}")

    @property
    def sweeping(self) -> bool:
        """Whether any of the size, shape and iteration sweeps runs."""
        return bool(self.patch_fractions or self.patch_shapes or self.iterations)


PRESET_FOLDER = Path(__file__).parent / "presets" / "evaluate"
"""The evaluate presets, one YAML file each (`quick`, `standard`, `full`, `ablation`, `tiny`), every
setting that differs from `EvaluateConfig`'s defaults written beside the reason for it."""


RUN_FIELDS = frozenset(item.name for item in fields(RunConfig))
"""The run's sections, which a config file or an override may also give beside the evaluation's
fields (`online: ...`, `--set online.iterations=50`, a demo config's way): they are the `run`'s."""


def under_run(data: dict) -> dict:
    """`data` with the run's sections that stand beside the evaluation's fields moved into its `run`."""
    side = {key: value for key, value in data.items() if key in RUN_FIELDS}
    run = data.get("run") or {}
    if not side or not isinstance(run, dict):
        return data
    return {**{key: value for key, value in data.items() if key not in RUN_FIELDS}, "run": {**run, **side}}


def run_paths(assignments: list[str]) -> list[str]:
    """`section.field=value` overrides with the run's sections (`RUN_FIELDS`) read as `run.`'s."""
    return [f"run.{assignment}" if assignment.partition("=")[0].split(".")[0] in RUN_FIELDS else assignment
            for assignment in assignments]


def evaluate_config(data: dict, where: str, base: EvaluateConfig) -> EvaluateConfig:
    """`EvaluateConfig` sections of a YAML file (a preset's or the user's) on top of `base`; a `run`
    given as a name starts the run from that run preset (`train.run_config.preset`), with the
    settings of `base`'s task, and the run's sections may stand beside the evaluation's (`under_run`)."""
    if isinstance(data.get("run"), str):
        run = for_run_task(run_preset(data["run"]), base.run.task)
        base, data = replace(base, run=run), {key: value for key, value in data.items() if key != "run"}
    return from_dict(EvaluateConfig, under_run(data), where, base)


@functools.cache
def evaluate_preset(name: str) -> EvaluateConfig:
    """The evaluate preset `name`: its file in `PRESET_FOLDER` on top of `EvaluateConfig`'s defaults."""
    return evaluate_config(load_preset(PRESET_FOLDER, name, "evaluate preset"), "", EvaluateConfig())


def for_task(config: EvaluateConfig, task: str) -> EvaluateConfig:
    """The evaluation of a task: its run's settings (`train.run_config.for_task`) and its attacks
    (`TaskEvaluation.budgets`)."""
    return replace(config, run=for_run_task(config.run, task), attacks=task_evaluation(task).budgets(config.attacks))


def with_user_settings(config: EvaluateConfig, path: Path | None, assignments: list[str]) -> EvaluateConfig:
    """A YAML file's sections on top of `config`, then `section.field=value` overrides (all together)."""
    if path is not None:
        config = evaluate_config(load_yaml(path), str(path), config)
    return apply_overrides(EvaluateConfig, config, run_paths(assignments))


def load_evaluate_config(preset_name: str, path: Path | None, assignments: list[str],
                         task: str = "classification") -> EvaluateConfig:
    """An evaluate preset, then the task's settings (`for_task`), then the user's
    (`with_user_settings`)."""
    return with_user_settings(for_task(evaluate_preset(preset_name), task), path, assignments)
