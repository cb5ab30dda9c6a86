"""The evaluation grid's units of work shared between attacks: on a defender no patch can steer,
an attack that follows the camera's movement is the attack that holds the camera, and the policy
attack is the full-pipeline attack, so one run serves all their cells (`merge_followers`)."""

from __future__ import annotations

from dataclasses import fields

from reinead.attacks import Attack
from reinead.attacks.full_pipeline import FullPipeline
from reinead.attacks.policy import Policy
from reinead.defenses.base import Defense

NUMERICAL = ("follow_camera", "checkpointing")
"""Settings that change how an attack's gradient is computed, not what it optimises, on a defender
no patch can steer: following the camera (its gradient through the movement is zero there) and
recomputing observations in the backward pass (the same gradient)."""


def unsteered_twin(attack: Attack, held: Attack) -> bool:
    """Whether, on a defender no patch can steer, `attack` is the attack `held` that holds the
    camera: `held` itself but for following the camera's movement, or the policy attack beside the
    full-pipeline attack (its penalty on the actions has no gradient in the patch there, and it
    shifts every candidate's objective alike), with every other shared setting equal."""
    if getattr(held, "follow_camera", True) or attack is held:
        return False
    if isinstance(attack, Policy):
        kin = type(held) is FullPipeline
    else:
        kin = getattr(attack, "follow_camera", False) and isinstance(attack, type(held))
    shared = {f.name for f in fields(held)} & {f.name for f in fields(attack)}
    return kin and all(getattr(attack, name) == getattr(held, name) for name in shared - set(NUMERICAL))


Unit = list[tuple[Defense, str]]
"""A unit of work: cells judged from one run of one attack (or clean)."""


def merge_followers(units: list[Unit], built: dict[str, Attack]) -> list[Unit]:
    """The units with each cell of an attack that is, on a defender no patch can steer
    (`Defense.steered_by_views`), the twin of another (`unsteered_twin`) moved into the unit of
    that attack on that defender, so one run serves both cells (in the quick benchmark the camera
    follower's cell and the held one's were the same to the bit, and the follower cost 126 s)."""
    held = {name: next((other for other in built if unsteered_twin(attack, built[other])), None)
            for name, attack in built.items()}
    alone = {(unit[0][0].name, unit[0][1]): unit for unit in units if len(unit) == 1}
    kept = []
    for unit in units:
        defense, name = unit[0]
        host = alone.get((defense.name, held.get(name)))
        if len(unit) == 1 and host is not None and not defense.steered_by_views:
            host.append(unit[0])
        else:
            kept.append(unit)
    return kept
