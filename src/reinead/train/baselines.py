"""The models `reinead evaluate`'s defenders need beyond the Rein-EAD run: the passive baselines'
(the segmenters of SAC and PatchZero, DOA's fine-tuned backbone), EAD's defender and the sided
variant's (`train.sided`), each trained once on the run's world and kept in the artefact store
with the settings it was made with.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import torch
from torch import nn

from reinead.config import to_dict
from reinead.defenses.registry import DEFENSES
from reinead.defenses.rein_ead import FixedTour
from reinead.errors import ConfigError
from reinead.io import load_state
from reinead.models.backbone import freeze
from reinead.models.defender import ActiveDefender
from reinead.models.segmenter import PatchSegmenter, freeze_segmenter
from reinead.train.artefacts import Artefacts
from reinead.train.doa import train_doa
from reinead.train.ead import EADConfig, train_ead
from reinead.train.online import train_online
from reinead.train.run_config import BaselinesConfig, RunConfig
from reinead.train.segmenter import SegmenterConfig, train_segmenter
from reinead.train.sided import SidedConfig, sided_run
from reinead.train.stage_checkpoints import RUN_DEFAULTS, STAGE_SECTIONS, saved_peak
from reinead.train.tour import TourConfig, search_fixed_tour
from reinead.train.trained import Baselines, Trained, build_defender, perception_backbone


def trained_once(store: Artefacts, name: str, config: dict, train: Callable[[], tuple[nn.Module, dict]],
                 build: Callable[[], nn.Module]) -> tuple[nn.Module, dict, float, float]:
    """A baseline's model, its metrics, its training seconds and peak MiB, from the store when it
    was made with `config`, else trained (by rank 0 of a distributed run) and saved there first."""
    def make() -> dict:
        model, metrics = train()
        return {"state": model.state_dict(), "metrics": metrics}

    saved = store.made_once(name, config, make, ("state", "metrics", "seconds"))
    model = build()
    load_state(model, saved["state"], store.path(name), f"{name} checkpoint")
    return model, saved["metrics"], saved["seconds"], saved_peak(saved)


def ead_defender(trained: Trained, run: RunConfig, settings: EADConfig, device: str) -> tuple[ActiveDefender, dict]:
    """EAD's defender: the run's offline-phase defender trained further by `train.ead`, with the
    run's bank, horizon and seed."""
    if trained.offline_state is None or trained.bank is None:
        raise ConfigError("EAD trains from the run's offline phase and OAPA bank, which a loaded run lacks")
    defender = build_defender(trained.world, trained.backbone, run, trained.task.num_outputs).to(device)
    defender.load_state_dict(trained.offline_state)
    rng, generator = np.random.default_rng(run.seed), torch.Generator().manual_seed(run.seed)
    metrics = train_ead(trained.world, trained.backbone, defender, trained.task, trained.bank, run.dynamics,
                        run.dynamics.horizon, settings, rng, generator)
    return defender, metrics


HEADS = ("action_head.", "value_head.", "log_std")
"""The defender's state entries that the offline phase leaves untrained (its policy is uniform)."""


def sided_defender(trained: Trained, run: RunConfig, settings: SidedConfig, device: str
                   ) -> tuple[ActiveDefender, dict]:
    """The sided variant's defender: its heads initialised as the run's are (by its seed), the
    perception model of the run's offline phase, then the online phase of `sided_run` from the
    random streams the run's own online phase started from."""
    if trained.offline_state is None or trained.offline_streams is None or trained.bank is None:
        raise ConfigError("the sided variant trains from the run's offline phase and OAPA bank, which a loaded "
                          "run lacks")
    config = sided_run(run, settings)
    torch.manual_seed(run.seed)  # the heads' initial weights, drawn as the run's own stages draw them
    defender = build_defender(trained.world, trained.backbone, config, trained.task.num_outputs).to(device)
    perception = {key: value for key, value in trained.offline_state.items() if not key.startswith(HEADS)}
    defender.load_state_dict({**defender.state_dict(), **perception})
    rng, generator = np.random.default_rng(), torch.Generator()
    rng.bit_generator.state = trained.offline_streams[0]
    generator.set_state(trained.offline_streams[1])
    train_online(trained.world, trained.backbone, defender, trained.task, trained.bank, config.dynamics,
                 config.dynamics.horizon, config.online, rng, generator)
    return defender, {}


def fixed_tour(trained: Trained, run: RunConfig, settings: TourConfig) -> tuple[FixedTour, dict]:
    """The best fixed tour for the run's trained defender, searched on its training scenes with its
    OAPA bank."""
    if trained.bank is None:
        raise ConfigError("the fixed tour is searched on the run's OAPA bank, which a loaded run lacks")
    return search_fixed_tour(trained.world, trained.backbone, trained.defender, trained.task, trained.bank,
                             run.dynamics, run.dynamics.horizon, settings)


def train_baselines(trained: Trained, run: RunConfig, settings: BaselinesConfig, defenders: Sequence[str],
                    folder: Path, device: str = "cpu") -> Baselines:
    """The models that `defenders` need beyond the run (the segmenters, DOA's backbone, EAD's and
    the sided variant's defenders, the best fixed tour), trained on the run's world against its
    frozen backbone and kept in the artefact store `folder`; each is saved with the run sections it
    builds on (the backbone's, the offline phase's for EAD, the online phase's for the sided
    variant, which takes the run's online settings, and for the tour) and its own settings."""
    world, task, backbone = trained.world, trained.task, trained.backbone
    # A segmenter learns in the run's own region, on the backbone of its pretraining one; the run's
    # seed stays in the key, as the models were saved with it before the backbone stage dropped it.
    sections = to_dict(run)
    after = {stage: {section: sections[section] for section in {*STAGE_SECTIONS[stage], "pretraining_dynamics",
                                                                "seed"}}
             for stage in ("backbone", "offline", "online")}

    def segmenter(key: str) -> tuple:
        chosen: SegmenterConfig = getattr(settings, key)
        return (key, "backbone", lambda: train_segmenter(world, backbone, task, run.dynamics, chosen, device=device),
                lambda: PatchSegmenter(chosen.width, chosen.levels), freeze_segmenter)

    recipes = {  # stage: (the DefenseParts field, the run stage it builds on, train, build an empty one, finish)
        "segmenter": segmenter("segmenter"),
        "segmenter_dagger": segmenter("segmenter_dagger"),
        "doa": ("doa_backbone", "backbone",
                lambda: train_doa(world, backbone, task, run.dynamics, settings.doa, device=device),
                lambda: perception_backbone(run, world), freeze),
        "ead": ("ead_defender", "offline", lambda: ead_defender(trained, run, settings.ead, device),
                lambda: build_defender(world, backbone, run, task.num_outputs), lambda model: model.eval()),
        "sided": ("sided_defender", "online", lambda: sided_defender(trained, run, settings.sided, device),
                  lambda: build_defender(world, backbone, sided_run(run, settings.sided), task.num_outputs),
                  lambda model: model.eval()),
        "tour": ("fixed_tour", "online", lambda: fixed_tour(trained, run, settings.tour),
                 lambda: FixedTour(run.dynamics.horizon), lambda model: model),
    }
    needed = {stage for name in defenders for stage in DEFENSES[name].stages}
    models, metrics, seconds, peaks = {}, {}, {}, {}
    store = Artefacts(folder, {**RUN_DEFAULTS, **to_dict(BaselinesConfig())})
    for stage, (part, builds_on, train, build, finish) in recipes.items():
        if stage in needed:
            model, metrics[stage], seconds[stage], peaks[stage] = trained_once(
                store, stage, {**after[builds_on], stage: to_dict(getattr(settings, stage))}, train, build)
            models[part] = finish(model.to(device))
    return Baselines(models, metrics, seconds, peaks)
