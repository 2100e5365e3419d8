"""The command line of cable-cosim: ``cable-cosim COMMAND ...`` (:func:`entry`, the console script)."""
from .main import entry, main

__all__ = ["entry", "main"]
