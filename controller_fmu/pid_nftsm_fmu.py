"""PythonFMU wrapper ``PidNftsm``: Van's TDE-based adaptive PID-NFTSM control, eqs. (17)-(22).

The law is :class:`controller_fmu.pid_nftsm.PidNftsmLaw`; its variables, the exchange rule and the FMU
state are :class:`controller_fmu.law_block.LawBlock`'s.
"""
from pythonfmu import Fmi2Slave

from controller_fmu.law_block import LawBlock
from controller_fmu.pid_nftsm import PidNftsmLaw


class PidNftsm(Fmi2Slave):

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.block = LawBlock(self, PidNftsmLaw)

    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self.block.setup_experiment(start_time, stop_time)

    def exit_initialization_mode(self):
        self.block.exit_initialization_mode()

    def do_step(self, current_time, step_size):
        return self.block.do_step(current_time, step_size)

    def get_real(self, vrs):
        return self.block.get_real(vrs)

    def set_real(self, vrs, values):
        self.block.set_real(vrs, values)

    def _get_fmu_state(self):
        return self.block.get_state()

    def _set_fmu_state(self, state):
        self.block.set_state(state)

    def _fmu_state_to_bytes(self, state):
        return self.block.state_to_bytes(state)

    def _fmu_state_from_bytes(self, data):
        return self.block.state_from_bytes(data)
