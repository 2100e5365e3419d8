"""The exchange rule of a continuous-time block on the communication grid: the plant and the reference."""
from __future__ import annotations

import contextlib
from collections.abc import Sequence

from fmu_support.block import Block, Slave, all_finite, refusing
from fmu_support.grid import TOLERANCE, CommunicationGrid


class ContinuousBlock(Block):
    """Exchange rule of a continuous-time block on the communication grid: the plant and the reference.

    No direct feedthrough: the outputs are functions of the state and the time only. In
    initialization mode they follow the parameters as they are set (as InitialUnknowns
    declares; while a value is not allowed, those of the last allowed ones); after
    ``setupExperiment(t0)`` they are the values at t0, after ``doStep(t, dt)`` those at t + dt.
    Inputs are held constant over each communication step (zero-order hold).

    A step must start at the FMU's time (within ``1e-7 max(dt, h0)``, h0 the grid's step, see
    :class:`fmu_support.grid.CommunicationGrid`; after ``SetFMUState``, the restored
    state's time). Any finite step dt > 0 is then integrated, of any size: a step of the
    grid from the grid's own points, any other (a variable step, a final step shorter than
    h0 down to a rounding remainder such as the 1e-13 s that ends a 2 s run on a clock of
    t += h) from its own start t over dt. The stop time of setupExperiment is not enforced.
    An output that would be non-finite raises.

    Subclasses add the variables, call :meth:`build` and :meth:`evaluate` at the end of their
    constructor and implement :meth:`build`, :meth:`evaluate` and :meth:`advance`.
    """

    STATE = (*Block.STATE, "grid_state")

    def __init__(self, slave: Slave, description: str | None = None) -> None:
        super().__init__(slave, description)
        self.grid = CommunicationGrid(0.0)

    @property
    def grid_state(self) -> tuple[float, float | None]:
        """(t0, h0) of the communication grid."""
        return self.grid.t0, self.grid.h0

    @grid_state.setter
    def grid_state(self, value: tuple[float, float | None]) -> None:
        self.grid = CommunicationGrid(value[0])
        self.grid.h0 = value[1]

    def build(self) -> None:
        """(Re)create the model from the parameters as set; raise if one is not allowed."""
        raise NotImplementedError

    def evaluate(self) -> None:
        """Set ``y`` to the outputs of the model at ``t``."""
        raise NotImplementedError

    def advance(self, current_time: float, step_size: float) -> None:
        """Advance the model over the communication step, set ``t`` to its end and ``y`` to the outputs there."""
        raise NotImplementedError

    def refresh(self, idx: Sequence[int]) -> None:
        if not self.initialized:
            with contextlib.suppress(Exception):  # a value not allowed is reported by exitInitializationMode
                self.build()
            self.evaluate()

    def tolerance(self, step_size: float) -> float:
        return TOLERANCE * max(step_size, self.grid.h0 or 0.0)

    def setup_experiment(self, start_time: float, stop_time: float | None = None,
                         tolerance: float | None = None) -> None:
        super().setup_experiment(start_time, stop_time)
        self.grid = CommunicationGrid(self.t)
        self.evaluate()

    def exit_initialization_mode(self) -> None:
        self.build()
        self.evaluate()
        self.initialized = True

    @refusing
    def do_step(self, current_time: float, step_size: float) -> bool:
        if not (current_time == self.grid.next and step_size == self.grid.h0 and self.error is None):
            self.check_step(current_time, step_size)  # the grid's next step passes it by construction
        self.advance(current_time, step_size)
        if not all_finite(self.y):
            self.check_outputs(range(len(self.y)), self.y)
        return True
