"""PythonFMU wrapper ``TdeSmc``: tau = M_bar (ddqd + lambda_1 de + K sat(s/phi)) + tau(t-L) - M_bar ddq(t-L), eq. (33).

A variable mapping only; the law is :class:`controller_fmu.tde_smc.TdeSmcLaw` and the
exchange semantics are described in :mod:`controller_fmu.controller_slave`.
"""
from pythonfmu import Fmi2Slave

from controller_fmu import controller_slave
from controller_fmu.tde_smc import TdeSmcLaw


class TdeSmc(Fmi2Slave):

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        controller_slave.setup(self, TdeSmcLaw)

    def exit_initialization_mode(self):
        controller_slave.exit_initialization_mode(self)

    def do_step(self, current_time, step_size):
        return controller_slave.do_step(self, current_time, step_size)
