"""`reinead demo`: train a run (`train.stages`), then evaluate its defenders on the held-out scenes.

The demo's defenders are the undefended backbone, random movement and Rein-EAD with the controls
of its policy; its report has the table of the run's geometry, the further blocks of other patch
sizes and the tables of the further geometries, each trained on its own. Its config, `DemoConfig`,
is the run's (`train.run_config.RunConfig`) with the settings of how the demo judges it.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path

from reinead.attacks import check_attacks
from reinead.config import apply_overrides, from_dict, load_preset, load_yaml, to_dict
from reinead.defenses.base import Defense
from reinead.defenses.registry import DEMO_DEFENSES, build_defenses
from reinead.errors import check_at_least
from reinead.eval.report import results_json
from reinead.eval.scenes import evaluation_scenes
from reinead.eval.tasks import task_evaluation
from reinead.eval.view_map import plot_view_map, view_map, view_map_table
from reinead.tasks import Task
from reinead.train.run_config import RunConfig, for_task
from reinead.train.run_config import preset as run_preset
from reinead.train.stages import Trained, defense_parts, train_stages
from reinead.world.dynamics import with_geometry
from reinead.world.patch import check_fraction
from reinead.world.world import World


@dataclass(frozen=True)
class DemoConfig(RunConfig):
    """A run's training settings (`RunConfig`'s sections, side by side with these) and how the demo
    judges it.

    Attributes:
        attacks: registry name -> parameters, the columns of the demo's tables.
        test_limit: judge N held-out scenes spread over the classes (None: all).
        block_fractions: patch sizes of the report's further blocks, each the same defenders
            and attacks on held-out scenes wearing a patch of that share of the front-view box
            (the first block wears `world.patch_fraction`). `reinead evaluate` has its patch-size
            sweep instead.
        block_limit: held-out scenes of each further block, spread over the classes (None:
            test_limit's).
        further_geometries: names of `world.dynamics.GEOMETRIES` that the demo also trains and judges in
            (each a whole run of its own, in the sub-folder of its name, with its own table).
    """

    attacks: dict = field(default_factory=lambda: {"mim": {"steps": 50}, "eot": {"steps": 50, "samples": 4},
                                                   "usp": {"steps": 50, "samples": 2}})
    test_limit: int | None = None
    block_fractions: tuple[float, ...] = ()
    block_limit: int | None = None
    further_geometries: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        super().__post_init__()
        for fraction in self.block_fractions:
            check_fraction(fraction)
        for name in self.further_geometries:
            with_geometry(self.dynamics, name)
        check_attacks(self.attacks)
        check_at_least(1, **{k: v for k, v in (("test_limit", self.test_limit), ("block_limit", self.block_limit))
                             if v is not None})


def run_settings(config: RunConfig) -> dict:
    """The fields of `RunConfig` in `config` (one that extends it, or not), by name."""
    return {item.name: getattr(config, item.name) for item in fields(RunConfig)}


PRESET_FOLDER = Path(__file__).parent / "presets" / "demo"
"""How the demo judges each run preset (`train.run_config.PRESET_FOLDER`), one YAML file of the same
name each, every setting that differs from `DemoConfig`'s defaults written beside its reason."""


@functools.cache
def demo_preset(name: str) -> DemoConfig:
    """The run preset `name` with its file of `PRESET_FOLDER` on top."""
    judging = DemoConfig(**run_settings(run_preset(name)))
    return from_dict(DemoConfig, load_preset(PRESET_FOLDER, name, "preset"), "", judging)


def load_demo_config(preset_name: str, path: Path | None, assignments: list[str], task: str | None = None
                     ) -> DemoConfig:
    """A demo preset, then the task's settings (its run's, `train.run_config.for_task`, then its
    demo's, `TaskEvaluation.demo_overrides` and its attacks), then a YAML file's sections on top,
    then `section.field=value` overrides (all together)."""
    config = demo_preset(preset_name)
    if task is not None:
        evaluation = task_evaluation(task)
        config = apply_overrides(DemoConfig, for_task(config, task), list(evaluation.demo_overrides))
        config = replace(config, attacks=evaluation.budgets(config.attacks))
    if path is not None:
        config = from_dict(DemoConfig, load_yaml(path), str(path), config)
    return apply_overrides(DemoConfig, config, assignments)


VIEW_MAP_DEFENSES = ("undefended", "rein_ead_single_view")
"""The defenders that answer from one view, whose clean accuracy the view map draws."""
VIEW_MAP_TITLE = "Views of the region: the patch in sight and single-view clean accuracy"


def demo_defenses(trained: Trained, config: RunConfig) -> dict[str, Defense]:
    """The demo's defenders by name (`DEMO_DEFENSES`): undefended, random movement, and Rein-EAD
    with the controls of its policy, all on the run's frozen backbone."""
    return build_defenses(DEMO_DEFENSES, defense_parts(trained, config))


def evaluate_blocks(config: DemoConfig, world: World, defenses: list[Defense], task: Task,
                    log: Callable[[str], None]) -> tuple[dict[str, str], dict[str, dict]]:
    """The further blocks of the report (`DemoConfig.block_fractions`): each block's table as a
    report section, and its results (in results.json's shape) by patch fraction."""
    sections, blocks = {}, {}
    for fraction in config.block_fractions:
        log(f"further block: a patch of {fraction:.0%} of the box")
        data = evaluation_scenes(world, config, config.block_limit or config.test_limit, fraction=fraction,
                                 task=task)
        results, _, block_sections = task_evaluation(config.task).grid(world, defenses, config.attacks, data,
                                                                       config.seed, log)
        title = f"Patch {fraction:.0%} of the box ({len(data.labels)} held-out scenes)"
        sections[title] = task_evaluation(config.task).table(results, block_sections)
        blocks[str(fraction)] = results_json(results, {"test_scenes": len(data.labels)})
    return sections, blocks


def run_demo(config: DemoConfig, folder: Path, log: Callable[[str], None] = print, device: str = "cpu") -> dict:
    """Train what is missing in `folder/checkpoints`, evaluate, write the report into `folder`;
    each of `config.further_geometries` is a run of its own in `folder/NAME`, its table a section
    of this report."""
    start = time.perf_counter()
    trained = train_stages(config, folder, log, device)
    world = trained.world
    stage = time.perf_counter()
    named = demo_defenses(trained, config)
    data = evaluation_scenes(world, config, config.test_limit, task=trained.task)
    defenses = list(named.values())
    evaluation = task_evaluation(config.task)
    results, extra, sections = evaluation.grid(world, defenses, config.attacks, data, config.seed, log)
    block_sections, blocks = evaluate_blocks(config, world, defenses, trained.task, log)
    views = view_map([named[name] for name in VIEW_MAP_DEFENSES], data, config.dynamics)
    sections = {**sections, **block_sections, VIEW_MAP_TITLE: view_map_table(views)}
    seconds = {**trained.seconds, "evaluation": time.perf_counter() - stage}
    for name in config.further_geometries:
        log(f"further geometry: {name} ({folder / name})")
        further = replace(config, dynamics=with_geometry(config.dynamics, name), further_geometries=())
        outcome = run_demo(further, folder / name, log, device)
        dynamics = further.dynamics
        sections[f"Geometry {name}: yaw {list(dynamics.yaw_range)}, pitch {list(dynamics.pitch_range)}, "
                 f"step {list(dynamics.max_step)} (own training, {folder / name})"] = outcome["table"]
        seconds[f"geometry_{name}"] = outcome["seconds"]["total"]
    seconds["total"] = time.perf_counter() - start
    meta = {"task": config.task, "backbone": trained.backbone_metrics, "patch_fraction": config.world.patch_fraction,
            "horizon": config.dynamics.horizon, "test_scenes": len(data.labels), **extra,
            **({"blocks": blocks} if blocks else {}), "view_map": asdict(views), "seconds": seconds,
            "config": to_dict(config)}
    table = evaluation.write(folder, results, meta, sections, dynamics=config.dynamics)
    evaluation.episode(named["rein_ead"], data, config.seed, folder / "episode.png")
    plot_view_map(views, folder / "view_map.png")
    return {"table": table, "sections": sections, "results": results, "seconds": seconds}
