"""``python -m master.cli``: the console script ``cable-cosim``."""
from .main import entry

entry()
