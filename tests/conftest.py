"""Shared fixtures: small worlds that build in a second."""

from __future__ import annotations

import pytest
import torch

from reinead.world.world import World, WorldConfig


@pytest.fixture(scope="session")
def small_world() -> World:
    """Three classes, two instances per split, 64 x 64."""
    return World(WorldConfig(classes=("mug", "car", "table"), train_instances=2, test_instances=2))


@pytest.fixture(scope="session")
def small_backbone(small_world):
    """The task of the small world and a small CNN trained on it, frozen (shared: never train it)."""
    from reinead.models.backbone import freeze
    from reinead.tasks import Classification
    from reinead.train.backbone import BackboneConfig, train_backbone
    from reinead.world.dynamics import OrbitDynamics

    task = Classification(3)
    backbone, _ = train_backbone(small_world, task, OrbitDynamics(), BackboneConfig(epochs=8, views_per_instance=32))
    return task, freeze(backbone)


@pytest.fixture(scope="session")
def sharp_world() -> World:
    """128 x 128 images, for pixel counts that need resolution."""
    return World(WorldConfig(classes=("mug", "house", "bottle"), train_instances=2, test_instances=1,
                             image_size=128, patch_fraction=0.3))


@pytest.fixture
def noise_patch(small_world: World) -> torch.Tensor:
    size = small_world.config.patch_texture_size
    return torch.rand(3, size, size, generator=torch.Generator().manual_seed(0))


@pytest.fixture(scope="session")
def trained_run(tmp_path_factory):
    """A whole tiny run trained once per session (about 20 s): a backbone near 70 % on 4 classes,
    an OAPA bank, and a Rein-EAD defender after its offline and online phases, in the visible
    region (the patch stays in sight, so attacks have something to break). The attack and
    evaluation tests run on it, so their attacks face a defender that has learned."""
    from dataclasses import replace

    from reinead.eval.demo import demo_defenses
    from reinead.train.oapa import OAPAConfig
    from reinead.train.run_config import preset
    from reinead.train.stages import train_stages
    from reinead.world.dynamics import OrbitDynamics

    config = replace(preset("tiny"), dynamics=OrbitDynamics(horizon=2), oapa=OAPAConfig(steps=5))
    trained = train_stages(config, tmp_path_factory.mktemp("trained_run"), log=lambda line: None)
    return trained, demo_defenses(trained, config)


SMALL_RUN = ("world.image_size=32",)
"""The tiny run at 32 x 32 pixels, a quarter of the renders' cost, for the tests of what comes after
training (the attack and evaluate commands)."""
DETECTION_RUN = ("world.image_size=32", "backbone.epochs=14", "offline.iterations=60")
"""The tiny detection run's settings in the tests that need its boxes to beat a guess (at 32 x 32
the clean AP was 42 % undefended and 39 % for Rein-EAD against 31 % for a box in the middle of
every image; with 8 epochs and 40 iterations the backbone fell below that box)."""


@pytest.fixture(scope="session")
def seed_stages(tmp_path_factory):
    """`seed(folder, task, overrides)`: the backbone, OAPA bank and offline phase of the tiny run
    with these settings, trained once per session (`train_stages`), copied into `folder` by
    `share_stages`, so that a command run there trains only what comes after them. For the
    tests whose subject is not the training; the demo test and the fault tests train their own."""
    from reinead.train.run_config import load_run_config
    from reinead.train.stage_checkpoints import share_stages
    from reinead.train.stages import train_stages

    library = tmp_path_factory.mktemp("stages")
    trained: dict[tuple, object] = {}

    def seed(folder, task: str = "classification", overrides: tuple[str, ...] = ()):
        config = load_run_config("tiny", None, list(overrides), task)
        source = library / f"{task}-{len(trained)}"
        key = (task, overrides)
        if key not in trained:
            train_stages(config, source, log=lambda line: None)
            trained[key] = source
        share_stages(trained[key], folder, config)
        assert (folder / "checkpoints" / "backbone.pt").is_file()  # the config matched: nothing trains twice
        return folder

    return seed


ONE_CLIMB = {"max_steps": 0, "restarts": 1, "selection_draws": 0}
"""An adaptive attack's protocol cut to one climb of exactly `steps` iterations, each scene's best
iterate kept by the climb's own objective: for the tests whose subject is not the protocol."""
TINY_EVALUATION = ("evaluate", "--preset", "tiny", "--set", "run.world.image_size=32", "--set", "seeds=1",
                   "--set", 'attacks={"eot": {"steps": 2, "samples": 1}, "usp": {"steps": 1, "samples": 1, '
                            '"max_steps": 0, "restarts": 1, "selection_draws": 0}, '
                            '"policy": {"steps": 1, "samples": 1, "max_steps": 0, "restarts": 1, '
                            '"selection_draws": 0}}',
                   "--set", "iterations=[1,2]", "--set", "patch_fractions=[0.3]", "--set", "patch_shapes=[\"star\"]")
"""`reinead evaluate` on the tiny preset at 32 x 32 with one step of each attack: every defender, the
sweeps and the figures at the least cost. Its Rein-EAD run is `seed_stages`' (SMALL_RUN)."""


@pytest.fixture(scope="session")
def tiny_evaluation(tmp_path_factory, seed_stages):
    """The folder of one `TINY_EVALUATION` run (`--out ev` under a session folder), made once for
    the tests that read its report or resume into a copy of its trained defenders."""
    import subprocess
    import sys

    cwd = tmp_path_factory.mktemp("evaluation")
    seed_stages(cwd / "ev", overrides=SMALL_RUN)
    result = subprocess.run([sys.executable, "-m", "reinead", *TINY_EVALUATION, "--out", "ev"], capture_output=True,
                            text=True, cwd=cwd, timeout=600)
    assert result.returncode == 0, result.stderr[-2000:]
    return cwd / "ev"
