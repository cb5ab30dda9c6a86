"""Attack settings by preset: "paper" is every attack's defaults (the paper's values, which
the classes document, and for the adaptive attacks the evaluation protocol's: at least 100
iterations to convergence, 3 restarts, K = 16 draws, 32 selection draws; `attacks.adaptive`),
"quick" a smaller budget for a first look on 2 CPU cores."""

from __future__ import annotations

from reinead.errors import ConfigError

QUICK: dict[str, dict] = {
    "fgsm": {},
    "pgd": {"steps": 10},
    "mim": {"steps": 20},
    "eot": {"steps": 20, "samples": 4},
    "eot2d": {"steps": 20, "samples": 4},
    "uap": {"steps": 20, "samples": 4},
    "sib": {"steps": 20, "samples": 4},
    "genap": {"steps": 30, "samples": 4},
    "transfer": {"steps": 20, "samples": 4, "surrogate_epochs": 4},
    "rgf": {"queries": 200, "samples": 10},
    "nattack": {"queries": 200, "samples": 10},
    # The adaptive attacks below the protocol, to fit 2 cores: 20 fixed iterations (not 100 to
    # convergence), one climb (not 3), K = 4 draws of the defender's own randomness (not 16), each
    # scene's patch chosen on 8 fixed draws (not 32). The tables' captions count the cells whose
    # climbs were still gaining when they stopped.
    "usp": {"steps": 20, "samples": 2, "max_steps": 0, "restarts": 1, "selection_draws": 8},
    "perception": {"steps": 20, "samples": 2, "max_steps": 0, "restarts": 1, "selection_draws": 8},
    "policy": {"steps": 20, "samples": 4, "max_steps": 0, "restarts": 1, "selection_draws": 8},
    "full_pipeline": {"steps": 20, "samples": 4, "max_steps": 0, "restarts": 1, "selection_draws": 8},
    "full_pipeline_camera": {"steps": 20, "samples": 4, "max_steps": 0, "restarts": 1, "selection_draws": 8},
}
ATTACK_PRESETS = ("paper", "quick")


def preset_parameters(preset: str, name: str) -> dict:
    """The parameters a preset gives an attack."""
    if preset not in ATTACK_PRESETS:
        raise ConfigError(f"unknown attack preset {preset!r}; choose from {', '.join(ATTACK_PRESETS)}")
    return dict(QUICK.get(name, {})) if preset == "quick" else {}
