"""`reinead demo`: the evaluation driver (`pipeline.evaluate.run_evaluation`) at the demo's presets.

A demo preset is an `EvaluateConfig` that judges a run preset of the same name (`demo`, `paper`,
`full`, `tiny`) with the defenders the run alone builds (`DEMO_DEFENSES`: the undefended
backbone, random movement and Rein-EAD with the controls of its policy; no baseline trained),
MIM, EoT and USP, ten judge draws of each stochastic defender and no sweeps; its file in
`PRESET_FOLDER` writes what differs from that (the demo's own: 72 held-out scenes, the visible
setting as a further geometry).
"""

from __future__ import annotations

import functools
from dataclasses import replace
from pathlib import Path

from reinead.config import apply_overrides, load_preset
from reinead.defenses.base import Defense
from reinead.defenses.registry import DEMO_DEFENSES, build_defenses
from reinead.eval.cells import JUDGE_DRAWS
from reinead.eval.evaluate_config import EvaluateConfig, evaluate_config, for_task, with_user_settings
from reinead.eval.tasks import task_evaluation
from reinead.train.run_config import RunConfig
from reinead.train.run_config import preset as run_preset
from reinead.train.trained import Trained, defense_parts

DEMO_ATTACKS = {"mim": {"steps": 50}, "eot": {"steps": 100, "samples": 4},
                "usp": {"steps": 50, "samples": 2, "max_steps": 100, "restarts": 1, "selection_draws": 8}}
"""The demo's columns and their budgets, unless its preset says otherwise. EoT takes the paper's
N = 100 iterations (at M = 4 views a step, not 128, to fit 2 cores): its patch is made once, on the
backbone, for every defender, and at 50 its objective was still rising, the undefended ASR 83.8 %
where 100 give 92.6 (the demo's 72 scenes, docs/results.md). USP is cut from the protocol's
budget (docs/protocol.md: 100 to 1,000 iterations, 3 restarts, M = 10, 32 selection draws) to
50 to 100 iterations, one climb, M = 2 and 8 selection draws, to fit 2 cores."""

PRESET_FOLDER = Path(__file__).parent / "presets" / "demo"
"""How the demo judges each run preset (`train.run_config.PRESET_FOLDER`), one YAML file of the same
name each, every setting that differs from `demo_defaults` written beside its reason."""


def demo_defaults(run: str) -> EvaluateConfig:
    """How the demo judges the run preset `run` where its file is silent: the run's own defenders,
    each drawn per step, `DEMO_ATTACKS` on every held-out scene, ten judge draws, no sweeps."""
    return replace(EvaluateConfig(), run=run_preset(run), defenders=DEMO_DEFENSES, per_step_defenders=DEMO_DEFENSES,
                   attacks={name: dict(params) for name, params in DEMO_ATTACKS.items()}, test_limit=None,
                   seeds=JUDGE_DRAWS, patch_fractions=(), patch_shapes=(), iterations=())


@functools.cache
def demo_preset(name: str) -> EvaluateConfig:
    """The demo preset `name`: its file in `PRESET_FOLDER` on top of `demo_defaults(name)`."""
    return evaluate_config(load_preset(PRESET_FOLDER, name, "preset"), "", demo_defaults(name))


def load_demo_config(preset_name: str, path: Path | None, assignments: list[str], task: str = "classification"
                     ) -> EvaluateConfig:
    """A demo preset, then the task's settings (`eval.evaluate_config.for_task`, then its demo's,
    `TaskEvaluation.demo_overrides`), then the user's (a YAML file, then `section.field=value`
    overrides, where the run's sections may stand beside the evaluation's fields)."""
    config = for_task(demo_preset(preset_name), task)
    config = apply_overrides(EvaluateConfig, config, list(task_evaluation(task).demo_overrides))
    return with_user_settings(config, path, assignments)


def demo_defenses(trained: Trained, config: RunConfig) -> dict[str, Defense]:
    """The defenders a run alone builds (`DEMO_DEFENSES`): undefended, random movement, and Rein-EAD
    with the controls of its policy, all on the run's frozen backbone."""
    return build_defenses(DEMO_DEFENSES, defense_parts(trained, config))
