"""The error of input that is not allowed, shared by the master's modules and its command line (no imports)."""


class ConfigError(ValueError):
    """A run configuration value that is not allowed (the message names it)."""
