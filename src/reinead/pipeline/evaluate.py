"""`reinead evaluate` and `reinead demo` (a family of its presets, `eval.demo`): train what the
config's defenders need, then judge them (`eval.evaluation`).

It trains the Rein-EAD stages, reusing a demo run's checkpoints when they were made with the same
settings, and the segmenters of SAC and PatchZero, DOA's backbone and EAD's defender when the
defenders need them; it has them judged and the report written, and evaluates each further
geometry of the config the same way, as an evaluation of its own on the main run's backbone and
OAPA bank.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

from reinead.config import to_dict
from reinead.distributed import barrier, on_main, ranks
from reinead.eval.evaluate_config import EvaluateConfig
from reinead.eval.evaluation import cell_folder, judge, prepare_output, write_evaluation
from reinead.io import write_json
from reinead.pipeline.ablation import run_ablation
from reinead.train.baselines import train_baselines
from reinead.train.stage_checkpoints import reusable, share_stages
from reinead.train.stages import train_stages
from reinead.world.dynamics import with_geometry


def further_geometries(config: EvaluateConfig, folder: Path, resume: bool, device: str, log: Callable[[str], None],
                       reuse: Path | None, fresh: bool, stages: Path) -> tuple[dict[str, str], dict[str, float]]:
    """Each of `config.further_geometries` evaluated on its own in `folder/NAME` (its stages from
    `reuse/NAME` when they match), on the backbone and OAPA bank of the main run (trained in
    `stages`), with its own offline and online phases: its table as a report section, and its
    seconds."""
    sections, seconds = {}, {}
    for name in config.further_geometries:
        log(f"further geometry: {name} ({folder / name})")
        run = replace(config.run, dynamics=with_geometry(config.run.dynamics, name),
                      pretraining_dynamics=config.run.pretraining)
        further = replace(config, run=run, further_geometries=())
        outcome = run_evaluation(further, folder / name, resume, device, log,
                                 None if reuse is None else reuse / name, fresh, pretrained=stages)
        dynamics = run.dynamics
        sections[f"Geometry {name}: yaw {list(dynamics.yaw_range)}, pitch {list(dynamics.pitch_range)}, "
                 f"step {list(dynamics.max_step)} (the main run's backbone and OAPA bank, its own offline and "
                 f"online phases, {folder / name})"] = outcome["table"]
        seconds[f"geometry_{name}"] = outcome["seconds"]["total"]
    return sections, seconds


def run_evaluation(config: EvaluateConfig, folder: Path, resume: bool = False, device: str = "cpu",
                   log: Callable[[str], None] = print, reuse: Path | None = None, fresh: bool = False,
                   pretrained: Path | None = None) -> dict:
    """Train what is missing, have the defenders judged, write the report into `folder`. The
    Rein-EAD stages come from `reuse` (a demo's run folder) when it holds them made with
    `config.run`, else they are trained, or reused, in `folder` beside the baselines, taking what
    of them the run in `pretrained` made with the same settings (`share_stages`). `fresh` judges
    afresh, its cells in `folder/cells` (`eval.evaluation.prepare_output`, `cell_folder`)."""
    prepare_output(folder, config, resume, fresh)
    barrier()  # every rank has checked before rank 0 writes the config
    start = time.perf_counter()
    on_main(lambda: write_json(folder / "config.json", to_dict(config)))
    if config.kind == "ablation":
        table = run_ablation(config.run, folder, config.attacks, config.test_limit, config.seeds, device, log)
        return {"table": table, "seconds": {"total": time.perf_counter() - start}}
    stages = reuse if reuse is not None and reusable(reuse, config.run) else folder
    if pretrained is not None and stages == folder:
        on_main(lambda: share_stages(pretrained, folder, config.run))
    log(f"Rein-EAD stages from {stages}")
    trained = train_stages(config.run, stages, log, device)
    baselines = train_baselines(trained, config.run, config.baselines, config.defenders, folder / "checkpoints",
                                device)
    cells = cell_folder(folder, fresh)
    judged = judge(config, trained, baselines, cells, log)
    seconds = {"training": {**trained.seconds, **baselines.seconds}, "evaluation": judged.seconds}
    geometry_sections, geometry_seconds = further_geometries(config, folder, resume, device, log, reuse, fresh,
                                                             stages)
    if not ranks().main:  # rank 0 writes the report
        return {"table": "", "results": judged.results, "seconds": {"total": time.perf_counter() - start}}
    return write_evaluation(config, folder, cells, judged, trained, baselines, geometry_sections,
                            {**seconds, **geometry_seconds}, start)
