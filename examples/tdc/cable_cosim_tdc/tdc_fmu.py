"""PythonFMU wrapper (FMI 2.0) ``Tdc``: classic time-delay control (:class:`cable_cosim_tdc.tdc.TdcLaw`).

Its variables, the exchange rule and the FMU state are :class:`controller_fmu.law_block.LawBlock`'s.
"""
from pythonfmu import Fmi2Slave

from cable_cosim_tdc.tdc import TdcLaw
from controller_fmu.law_block import LawBlock
from fmu_support.slave import BlockMethods


class Tdc(BlockMethods, Fmi2Slave):

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.block = LawBlock(self, TdcLaw)
