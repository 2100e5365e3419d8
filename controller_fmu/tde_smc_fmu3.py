"""PythonFMU3 wrapper ``TdeSmc`` (FMI 3.0) of eq. (33).

tau = M_bar (ddqd + lambda_1 de + K sat(s/phi)) + tau(t-L) - M_bar ddq(t-L).

The law is :class:`controller_fmu.tde_smc.TdeSmcLaw`; its variables, the exchange rule and the FMU
state are :class:`controller_fmu.law_block.LawBlock`'s.
"""
from __future__ import annotations

from typing import Any

from pythonfmu3 import Fmi3Slave

from controller_fmu.law_block import LawBlock
from controller_fmu.tde_smc import TdeSmcLaw
from fmu_support.slave3 import BlockMethods3


class TdeSmc(BlockMethods3, Fmi3Slave):

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.block = LawBlock(self, TdeSmcLaw)
