"""The errors a user can cause, so the CLI can report them in one line and exit non-zero, the
range checks that raise them, and the one-line warning of a fault the run repaired itself."""

import sys


class ReineadError(Exception):
    """Base class of every error caused by input: the CLI prints its message, not a trace."""


class ConfigError(ReineadError, ValueError):
    """A setting is out of range or unknown (a patch fraction, a class name, a shape)."""


class TrainingError(ReineadError, RuntimeError):
    """Training cannot go on (a NaN or an infinity in a loss or a gradient); the last good
    checkpoint is kept."""


class AssetError(ReineadError, ValueError):
    """A mesh folder or mesh file cannot be used (missing, empty, no faces, unreadable)."""


def check_positive(**values: float) -> None:
    """Refuse any value that is not > 0, naming it."""
    for key, value in values.items():
        if not value > 0:
            raise ConfigError(f"{key} must be positive, got {value}")


def check_at_least(low: float, **values: float) -> None:
    """Refuse any value below `low`, naming it (counts: iterations, batches, epochs)."""
    for key, value in values.items():
        if not value >= low:
            raise ConfigError(f"{key} must be at least {low}, got {value}")


def check_within(low: float, high: float, **values: float) -> None:
    """Refuse any value outside [low, high], naming it (shares, probabilities, discounts)."""
    for key, value in values.items():
        if not low <= value <= high:
            raise ConfigError(f"{key} must lie in [{low}, {high}], got {value}")


def warn(message: str) -> None:
    """One line on stderr about something the run repaired and went on from."""
    print(f"reinead: warning: {message}", file=sys.stderr)
