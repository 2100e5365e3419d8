"""PythonFMU3 wrapper (FMI 3.0) ``Tdc``: classic time-delay control (:class:`cable_cosim_tdc.tdc.TdcLaw`).

Its variables, the exchange rule and the FMU state are :class:`controller_fmu.law_block.LawBlock`'s.
"""
from pythonfmu3 import Fmi3Slave

from cable_cosim_tdc.tdc import TdcLaw
from controller_fmu.law_block import LawBlock
from fmu_support.slave3 import BlockMethods3


class Tdc(BlockMethods3, Fmi3Slave):

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.block = LawBlock(self, TdcLaw)
