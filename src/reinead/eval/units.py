"""The evaluation grid's units of work shared between attacks: an attack that follows the
camera's movement is, on a defender no patch can steer, the attack that holds the camera, so one
run of it serves both cells (`merge_followers`)."""

from __future__ import annotations

from dataclasses import fields

from reinead.attacks import Attack
from reinead.defenses.base import Defense


def holds_the_camera(following: Attack, held: Attack) -> bool:
    """Whether `following` is the attack `held` but for following the camera's movement."""
    if not getattr(following, "follow_camera", False) or getattr(held, "follow_camera", True):
        return False
    return isinstance(following, type(held)) and all(
        getattr(following, f.name) == getattr(held, f.name) for f in fields(held) if f.name != "follow_camera")


Unit = list[tuple[Defense, str]]
"""A unit of work: cells judged from one run of one attack (or clean)."""


def merge_followers(units: list[Unit], built: dict[str, Attack]) -> list[Unit]:
    """The units with each cell of an attack that follows the camera, on a defender no patch can
    steer (`Defense.steered_by_views`), moved into the unit of the same attack holding the camera
    on that defender: its gradient through the camera's movement is zero, so one run serves both
    cells (in the quick benchmark the two were the same to the bit, and the follower cost 126 s)."""
    held = {name: next((other for other in built if holds_the_camera(attack, built[other])), None)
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
