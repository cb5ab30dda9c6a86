"""The ablation of table 2 (each ingredient of Rein-EAD added in turn) and of table 4 (the
reward), as one evaluation: every variant is a run of the same world and backbone with some
settings changed, trained in its own folder, then attacked beside the passive baselines.

Table 2's rows, on top of the demo run (OAPA with PGD, the dense reward, horizon H):
- perception_model: the perception model alone, trained offline without patches and moving at
  random at test time (no learned policy, no OAPA);
- policy_model: + the learned policy, one step (H = 1);
- multi_step: + multi-step interaction (the run's H);
- oapa_fgsm: + OAPA with FGSM patches;
- oapa_pgd: + OAPA with PGD patches (Rein-EAD as the demo trains it).
Table 4's: reward_dense (= oapa_pgd), reward_entropy, reward_binary. And one more ingredient
the issue asks about: no_entropy, oapa_pgd without the entropy term lambda H(y_t) of J_percep.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from reinead.config import apply_overrides, to_dict
from reinead.defenses.base import Defense
from reinead.defenses.registry import build_defenses
from reinead.defenses.rein_ead import ReinEAD
from reinead.distributed import on_main, ranks
from reinead.eval.grid import evaluate
from reinead.eval.report import write_report
from reinead.eval.scenes import evaluation_scenes
from reinead.train.run_config import RunConfig
from reinead.train.stage_checkpoints import share_stages
from reinead.train.stages import train_stages
from reinead.train.trained import defense_parts

NO_OAPA = ["offline.r_patch=0", "online.r_patch=0"]


@dataclass(frozen=True)
class Variant:
    """One row: overrides of the run's settings and the policy the trained model moves with (its
    samples, as `rein_ead`'s, or uniform random actions)."""

    overrides: tuple[str, ...]
    policy: str = "sample"


VARIANTS: dict[str, Variant] = {
    "perception_model": Variant((*NO_OAPA, "online.iterations=0"), "uniform"),
    "policy_model": Variant((*NO_OAPA, "dynamics.horizon=1")),
    "multi_step": Variant(tuple(NO_OAPA)),
    "oapa_fgsm": Variant(("oapa.attack=fgsm",)),
    "oapa_pgd": Variant(()),
    "reward_entropy": Variant(("online.reward=entropy",)),
    "reward_binary": Variant(("online.reward=binary",)),
    "no_entropy": Variant(("offline.entropy_weight=0", "online.entropy_weight=0")),
}


def run_ablation(base: RunConfig, folder: Path, attacks: dict[str, dict], test_limit: int | None, seeds: int,
                 device: str = "cpu", log: Callable[[str], None] = print) -> str:
    """Train every variant (sharing the backbone, the bank and the offline phase with the earlier
    variants wherever their settings agree), evaluate them with undefended and random movement,
    and write the report into `folder`."""
    defenses: list[Defense] = []
    for index, (name, variant) in enumerate(VARIANTS.items()):
        config = apply_overrides(RunConfig, base, list(variant.overrides))

        def share(config: RunConfig = config, name: str = name, index: int = index) -> None:
            for earlier in list(VARIANTS)[:index]:
                share_stages(folder / earlier, folder / name, config)

        on_main(share)
        log(f"ablation variant {name}: {', '.join(variant.overrides) or 'the demo run'}")
        trained = train_stages(config, folder / name, log, device)
        if not defenses:
            defenses = list(build_defenses(("undefended", "random_movement"), defense_parts(trained, base)).values())
        defenses.append(ReinEAD(defense_parts(trained, config).body, trained.defender, config.dynamics.horizon, name,
                                variant.policy))
    data = evaluation_scenes(defenses[0].world, base, test_limit)
    results = evaluate(defenses[0].world, defenses, attacks, data, base.seed, log, seeds, folder / "grid")
    meta = {"variants": {name: list(v.overrides) for name, v in VARIANTS.items()}, "config": to_dict(base),
            "test_scenes": len(data.labels)}
    if not ranks().main:
        return ""
    return write_report(folder, results, meta, per_step=[d.name for d in defenses if d.name != "undefended"])
