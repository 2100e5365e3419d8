"""PythonFMU3 wrapper (FMI 3.0) ``PidNftsm``: Van's TDE-based adaptive PID-NFTSM control, eqs. (17)-(22).

The law is :class:`controller_fmu.pid_nftsm.PidNftsmLaw`; its variables, the exchange rule and the FMU
state are :class:`controller_fmu.law_block.LawBlock`'s.
"""
from __future__ import annotations

from typing import Any

from pythonfmu3 import Fmi3Slave

from controller_fmu.law_block import LawBlock
from controller_fmu.pid_nftsm import PidNftsmLaw
from fmu_support.slave3 import BlockMethods3


class PidNftsm(BlockMethods3, Fmi3Slave):

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.block = LawBlock(self, PidNftsmLaw)
