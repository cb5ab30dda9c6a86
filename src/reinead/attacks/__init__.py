"""Patch attacks through the 3-D world, registered by name (`create_attack`).

White box on the backbone: fgsm, pgd, mim, eot (3-D views, MeshAdv's form), eot2d (2-D
augmentations of the first view), uap, sib, genap, advcat. Transfer: transfer.
Query-based: rgf, nattack. Adaptive, on the whole defender: usp, perception, policy,
full_pipeline, full_pipeline_camera (through the camera's movement too).
"""

from reinead.attacks import (  # noqa: F401  (each module registers its attacks)
    advcat,
    eot,
    eot2d,
    full_pipeline,
    genap,
    nattack,
    perception,
    pgd,
    policy,
    rgf,
    sib,
    transfer,
    uap,
    usp,
)
from reinead.attacks.base import ATTACKS, THREATS, Attack, AttackResult, AttackTarget, check_attacks, create_attack

__all__ = ["ATTACKS", "THREATS", "Attack", "AttackResult", "AttackTarget", "check_attacks", "create_attack"]
