"""The errors a user can cause, so the CLI can report them in one line and exit non-zero."""


class ReineadError(Exception):
    """Base class of every error caused by input: the CLI prints its message, not a trace."""


class ConfigError(ReineadError, ValueError):
    """A setting is out of range or unknown (a patch fraction, a class name, a shape)."""


class AssetError(ReineadError, ValueError):
    """A mesh folder or mesh file cannot be used (missing, empty, no faces, unreadable)."""
