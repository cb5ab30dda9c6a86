"""Patch attacks through the 3-D world, registered by name (`create_attack`)."""

from reinead.attacks import sign_gradient  # noqa: F401  (registers fgsm, pgd, mim, eot, usp)
from reinead.attacks.base import ATTACKS, Attack, AttackResult, AttackTarget, create_attack

__all__ = ["ATTACKS", "Attack", "AttackResult", "AttackTarget", "create_attack"]
