"""The untrained world and networks the benchmarks time: speed and memory do not depend on the
weights."""

from __future__ import annotations

import torch

from reinead.world.world import World, WorldConfig


def untrained(train_instances: int, test_instances: int, horizon: int) -> tuple:
    """World, dynamics, task, frozen backbone and defender, untrained and seeded (speed and memory
    do not depend on the weights), on a world of all classes: what the benchmarks time."""
    from reinead.models.backbone import SmallCNN, freeze
    from reinead.models.defender import ActiveDefender
    from reinead.tasks import Classification
    from reinead.world.dynamics import OrbitDynamics

    torch.manual_seed(0)
    world = World(WorldConfig(train_instances=train_instances, test_instances=test_instances))
    dynamics = OrbitDynamics(horizon=horizon)
    task = Classification(len(world.class_names))
    backbone = freeze(SmallCNN(task.num_outputs))
    defender = ActiveDefender(backbone.num_features, task.num_outputs, dynamics.max_step, tuple(dynamics.low),
                              tuple(dynamics.high))
    return world, dynamics, task, backbone, defender
