"""reinead: Reinforced Embodied Active Defense against adversarial patches in 3-D worlds."""

from reinead.registration import ENV_ID, register

__version__ = "0.1.0"
__all__ = ["ENV_ID", "__version__"]

register()
