"""PythonFMU3 wrapper ``TdeDelay``: the TDE delayed-signal buffer as an FMI 3.0 FMU.

Its variables, the exchange rule and the FMU state are :mod:`signal_fmu.tde_block`'s.
"""
from __future__ import annotations

from typing import Any

from pythonfmu3 import Fmi3Slave

from fmu_support.slave3 import BlockMethods3
from signal_fmu.tde_block import TdeBlock


class TdeDelay(BlockMethods3, Fmi3Slave):

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.block = TdeBlock(self)
