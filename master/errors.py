"""The errors of input that is not allowed and of a missing package, shared by the master's modules and its
command line (no imports)."""


class ConfigError(ValueError):
    """A run configuration value that is not allowed (the message names it)."""


class DependencyError(ImportError):
    """A package the command needs cannot be imported (the message names it and how to install it)."""
