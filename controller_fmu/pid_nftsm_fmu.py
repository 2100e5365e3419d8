"""PythonFMU wrapper (FMI 2.0) ``PidNftsm``: Van's TDE-based adaptive PID-NFTSM control, eqs. (17)-(22).

The law is :class:`controller_fmu.pid_nftsm.PidNftsmLaw`; its variables, the exchange rule and the FMU
state are :class:`controller_fmu.law_block.LawBlock`'s.
"""
from __future__ import annotations

from typing import Any

from pythonfmu import Fmi2Slave

from controller_fmu.law_block import LawBlock
from controller_fmu.pid_nftsm import PidNftsmLaw
from fmu_support.slave import BlockMethods


class PidNftsm(BlockMethods, Fmi2Slave):

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.block = LawBlock(self, PidNftsmLaw)
