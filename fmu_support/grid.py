"""The fixed-step communication grid of a run, recovered from an importer's communication points.

Importers keep time in different ways: our master computes t_k = t0 + k h, libcosim counts
integer nanoseconds, fmpy's SSP runner and OMSimulator add h to a float (t += h). The
communication points then differ from t0 + k h in their last bits. A block that evaluates
at the grid's own points gives the same values whatever the importer's clock.
"""
from __future__ import annotations

#: how far a communication point or step may be from the grid, in steps: far above the rounding
#: errors of an importer's clock, far below any real offset
TOLERANCE = 1e-7


class CommunicationGrid:
    """The fixed-step grid t0 + k h0 of a run, recovered from an importer's communication points.

    ``t0`` is the start time, ``h0`` the first step size. A step (t, h) is the grid's step k
    when ``|h - h0| <= 1e-7 h0`` and ``|t - (t0 + k h0)| <= 1e-7 h0`` (rounding of the
    importer's time bookkeeping); any other step (a genuinely variable step, a final step
    shorter than h0) is off the grid and leaves ``h0`` unchanged.
    """

    def __init__(self, start_time: float = 0.0) -> None:
        self.t0 = float(start_time)
        self.h0: float | None = None
        self.next: float | None = None  # t0 + (k + 1) h0 after the grid's step k, else None
        self._k_next = 0

    def index(self, t: float, h: float) -> int | None:
        """k when the step (t, h) is the grid's step from t0 + k h0 (within the tolerance), else None."""
        if t == self.next and h == self.h0:  # the step after the grid's last one, exactly
            k = self._k_next
        else:
            if self.h0 is None:
                self.h0 = float(h)
            h0 = self.h0
            tol = TOLERANCE * h0
            if not (h0 > 0.0 and abs(h - h0) <= tol):
                self.next = None
                return None
            k = round((t - self.t0) / h0)
            if abs(t - (self.t0 + k * h0)) > tol:
                self.next = None
                return None
        self._k_next = k + 1
        self.next = self.t0 + (k + 1) * self.h0
        return k

    def snap(self, t: float, h: float) -> tuple[float, float]:
        """(t0 + k h0, h0) for the grid's step k, else (t, h) unchanged."""
        if t == self.next and h == self.h0:  # the step after the grid's last one, exactly (index's first case)
            n = self._k_next + 1
            self._k_next = n
            self.next = self.t0 + n * h
            return t, h
        k = self.index(t, h)
        if k is None or self.h0 is None:
            return t, h
        return self.t0 + k * self.h0, self.h0

    def end_of_step(self, t: float, h: float) -> float:
        """The communication point after the step (t, h): t0 + (k + 1) h0 on the grid, else t + h."""
        k = self.index(t, h)
        if k is None or self.h0 is None:
            return t + h
        return self.t0 + (k + 1) * self.h0
