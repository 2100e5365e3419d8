"""PythonFMU wrapper ``PidNftsm``: Van's TDE-based adaptive PID-NFTSM control, eqs. (17)-(22)

A variable mapping only; the law is :class:`controller_fmu.pid_nftsm.PidNftsmLaw` and the
exchange semantics are described in :mod:`controller_fmu.controller_slave`.
"""
from pythonfmu import Fmi2Slave

from controller_fmu import controller_slave
from controller_fmu.pid_nftsm import PidNftsmLaw


class PidNftsm(Fmi2Slave):

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        controller_slave.setup(self, PidNftsmLaw)

    def exit_initialization_mode(self):
        controller_slave.exit_initialization_mode(self)

    def do_step(self, current_time, step_size):
        return controller_slave.do_step(self, current_time, step_size)
