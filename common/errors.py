"""The one error hierarchy of mts.

Every error the project raises on purpose derives from :class:`MtsError`, so a
command-line entry point can catch exactly one type, print its one-line message
and exit with code 2.
"""


class MtsError(Exception):
    """Base of every error mts raises on purpose."""


class ConfigError(MtsError):
    """A configuration value, key or file is invalid (names key, value and allowed range)."""


class DecodeError(MtsError):
    """A message or file could not be decoded into a valid object."""


class ModelError(MtsError):
    """Model inputs are inconsistent (shapes, probabilities out of range, ...)."""


class RunError(MtsError):
    """A run could not be carried out (missing process, timeout, ...)."""
