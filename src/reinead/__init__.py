"""reinead: Reinforced Embodied Active Defense against adversarial patches in 3-D worlds.

The public names, imported on first use so that `import reinead` stays light (no torch):

- `ENV_ID`, `__version__`: the Gymnasium environment's id (registered on import) and the version.
- `World`, `WorldConfig`: the 3-D world (scenes, camera, differentiable renderer) and its settings.
- `load_run`: a trained run back from its folder (`reinead train --out`, `reinead demo --out`).
- `run_defenses`: the defenders a trained run alone builds, by name.
- `evaluation_scenes`: a run's held-out scenes, the ones every defender is judged on.
- `attack_defense`: one registered attack against one defender on those scenes.
- `evaluate`: every defender clean and under every attack, with the tables' figures.
- `ATTACKS`, `create_attack`, `register_attack`: the attack registry.
- `DEFENSES`, `build_defenses`, `defense_parts`: the defence registry, and what a run's defenders are
  built from.

docs/python.md has a worked example.
"""

from __future__ import annotations

import importlib
import os
from pathlib import Path
from typing import Any

from reinead import registration

ENV_ID = registration.ENV_ID
"""The Gymnasium id of the embodied environment, `gym.make(reinead.ENV_ID)`: 64 x 64 uint8 views of
an object, the camera moved by each action (`gym.make_vec` builds the vector form)."""

__version__ = "0.1.0"
"""The package's version."""

_LAZY: dict[str, tuple[str, str]] = {
    "World": ("reinead.world.world", "World"),
    "WorldConfig": ("reinead.world.world", "WorldConfig"),
    "run_defenses": ("reinead.eval.demo", "demo_defenses"),
    "evaluation_scenes": ("reinead.eval.scenes", "evaluation_scenes"),
    "attack_defense": ("reinead.eval.attack_report", "attack_defense"),
    "evaluate": ("reinead.eval.grid", "evaluate"),
    "ATTACKS": ("reinead.attacks", "ATTACKS"),
    "create_attack": ("reinead.attacks", "create_attack"),
    "register_attack": ("reinead.attacks.base", "register"),
    "DEFENSES": ("reinead.defenses.registry", "DEFENSES"),
    "build_defenses": ("reinead.defenses.registry", "build_defenses"),
    "defense_parts": ("reinead.train.trained", "defense_parts"),
}
"""Each lazy public name: the module it lives in and its name there. The attacks' names go through
`reinead.attacks`, whose import registers every attack."""

_DATA_DOCS = {
    "ATTACKS": "Every registered attack class by its name (`reinead attack --list`); `create_attack` builds one.",
    "DEFENSES": "Every defender by name, in the order of the paper's tables: how each is built from a run's "
                "parts and the training stages it needs; `build_defenses` builds some.",
}
"""The docstrings of the lazy public names that are data (a dict has no docstring of its own)."""

__all__ = ["ENV_ID", "__version__", "load_run", *_LAZY]


def load_run(path: str | os.PathLike, device: str = "cpu") -> tuple[Any, Any]:
    """A trained run back from its folder (`reinead train --out`, `reinead demo --out`), its
    checkpoints folder or its `defender_online.pt`: `(trained, config)`, the trained models
    (`trained.world`, `.backbone`, `.defender`, ...) and the `RunConfig` they were trained with.
    The networks go to `device`; nothing is trained, and a missing stage is an error."""
    from reinead.train.trained import load_trained

    return load_trained(Path(path), device)


def __getattr__(name: str) -> Any:
    """A public name, imported from its module on first access and kept here."""
    if name not in _LAZY:
        raise AttributeError(f"module 'reinead' has no attribute {name!r}")
    module, attribute = _LAZY[name]
    if module.startswith("reinead.attacks"):
        importlib.import_module("reinead.attacks")
    value = getattr(importlib.import_module(module), attribute)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})


registration.register()
