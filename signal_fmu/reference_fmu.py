"""PythonFMU wrapper ``Reference``: the reference trajectories as an FMI 2.0 FMU.

Its variables, the exchange rule and the FMU state are :mod:`signal_fmu.reference_block`'s.
"""
from __future__ import annotations

from typing import Any

from pythonfmu import Fmi2Slave

from fmu_support.slave import BlockMethods
from signal_fmu.reference_block import ReferenceBlock


class Reference(BlockMethods, Fmi2Slave):

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.block = ReferenceBlock(self)
