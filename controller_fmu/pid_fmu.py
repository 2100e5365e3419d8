"""PythonFMU wrapper (FMI 2.0) ``Pid``: tau = K_p e + K_i int e + K_d de per joint.

The law is :class:`controller_fmu.pid.PidLaw`; its variables, the exchange rule and the FMU
state are :class:`controller_fmu.law_block.LawBlock`'s.
"""
from __future__ import annotations

from typing import Any

from pythonfmu import Fmi2Slave

from controller_fmu.law_block import LawBlock
from controller_fmu.pid import PidLaw
from fmu_support.slave import BlockMethods


class Pid(BlockMethods, Fmi2Slave):

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.block = LawBlock(self, PidLaw)
