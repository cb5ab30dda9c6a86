"""Run by `test_distributed.py` under torchrun (or alone): a tiny training run and a tiny
evaluation grid, writing each rank's parameters and rank 0's figures into the folder given."""

import json
import sys
from pathlib import Path

import torch

from reinead.config import apply_overrides
from reinead.distributed import init_from_environment, leave
from reinead.eval.demo import demo_defenses
from reinead.eval.grid import evaluate
from reinead.eval.scenes import held_out_scenes
from reinead.train.run_config import RunConfig, preset
from reinead.train.stages import train_stages


def main(out: Path) -> None:
    me = init_from_environment("cpu")
    config = apply_overrides(RunConfig, preset("tiny"), ["world.image_size=32", "offline.iterations=3",
                                                          "online.iterations=2", "offline.batch=8", "online.batch=8"])
    trained = train_stages(config, out / "run", log=lambda line: None)
    flat = torch.cat([p.detach().reshape(-1) for p in trained.defender.parameters()])
    torch.save(flat, out / f"parameters-rank-{me.rank}.pt")
    defenses = list(demo_defenses(trained, config).values())
    data = held_out_scenes(trained.world, config.dynamics, seed=3, limit=6)
    attacks = {"fgsm": {}, "usp": {"steps": 1, "samples": 1, "max_steps": 0, "restarts": 1, "selection_draws": 0}}
    results = evaluate(trained.world, defenses, attacks, data, log=lambda line: None, seeds=2, folder=out / "grid")
    if me.main:
        (out / "results.json").write_text(json.dumps({name: r.asr | {"clean": r.clean_accuracy}
                                                      for name, r in results.items()}))
    leave()


if __name__ == "__main__":
    main(Path(sys.argv[1]))
