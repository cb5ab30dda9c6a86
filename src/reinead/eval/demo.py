"""`reinead demo`: train a run (`train.stages`), then evaluate its defenders on the held-out scenes.

The demo's defenders are the undefended backbone, random movement and Rein-EAD with the controls
of its policy; its report has the table of the run's geometry, the further blocks of other patch
sizes and the tables of the further geometries, each trained on its own.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, replace
from pathlib import Path

from reinead.config import to_dict
from reinead.defenses.base import Defense
from reinead.defenses.registry import DEMO_DEFENSES, build_defenses
from reinead.eval.report import results_json
from reinead.eval.scenes import HeldOutScenes, held_out_scenes
from reinead.eval.tasks import task_evaluation
from reinead.eval.view_map import plot_view_map, view_map, view_map_table
from reinead.tasks import Task
from reinead.train.run_config import RunConfig
from reinead.train.stages import Trained, defense_parts, train_stages
from reinead.world.dynamics import with_geometry
from reinead.world.world import World

VIEW_MAP_DEFENSES = ("undefended", "rein_ead_single_view")
"""The defenders that answer from one view, whose clean accuracy the view map draws."""
VIEW_MAP_TITLE = "Views of the region: the patch in sight and single-view clean accuracy"


def demo_defenses(trained: Trained, config: RunConfig) -> dict[str, Defense]:
    """The demo's defenders by name (`DEMO_DEFENSES`): undefended, random movement, and Rein-EAD
    with the controls of its policy, all on the run's frozen backbone."""
    return build_defenses(DEMO_DEFENSES, defense_parts(trained, config))


def evaluation_scenes(world: World, config: RunConfig, limit: int | None = None, shape: str | None = None,
                      fraction: float | None = None, task: Task | None = None) -> HeldOutScenes:
    """The run's held-out test scenes and their first views, the same for every evaluation of it,
    with the task's targets when it is given."""
    return held_out_scenes(world, config.dynamics, config.seed + 7, limit, shape, fraction, task)



def evaluate_blocks(config: RunConfig, world: World, defenses: list[Defense], task: Task,
                    log: Callable[[str], None]) -> tuple[dict[str, str], dict[str, dict]]:
    """The further blocks of the report (`RunConfig.block_fractions`): each block's table as a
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


def run_demo(config: RunConfig, folder: Path, log: Callable[[str], None] = print, device: str = "cpu") -> dict:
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
