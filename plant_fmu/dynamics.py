"""Dynamics of the cable-driven 2-DOF flexible-joint manipulator, paper eqs. (1)-(3) and (29)-(32).

    J ddtheta + D_m dtheta + tau_j = tau                          (1)
    M(q) ddq + C(q, dq) dq + G(q) + F(dq) + tau_d = tau_j          (2)
    tau_j = k_p (theta - q) + k_d (dtheta - dq)                    (3)

with M (29), C dq (30), G (31) and F (32), sign(0) = 0. The second row of (30) is the
physical ``l1 l2 m2 s2 dq1^2``: the printed ``l1 l2 m2 s2 dq2^2`` is not the Coriolis
force of this M (dM/dt - 2C is then not skew-symmetric, and energy is not conserved).

The model has two forms. The methods of :class:`CablePlantModel` write it as above
(:meth:`~CablePlantModel.derivatives`); :mod:`plant_fmu.kernels` writes it once more as
plain functions of floats with the constants bound, and that is what the integrator runs:
compiled when the FMU carries the compiled kernels (:mod:`fmu_support.compiled`), else in
Python, with results within rounding of each other.

:meth:`CablePlantModel.step` is classical RK4 with ``n_substeps`` equal sub-steps, the
motor torque held over the step and the disturbance evaluated at the stage times.
Coulomb friction is a stick-slip law: velocity reversals, sticking and release are
located inside the sub-steps, and a stuck joint's velocity is exactly 0.0. How, and
how it is checked: ``docs/plant.md``.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from types import ModuleType

import numpy as np

from fmu_support.compiled import load

from . import kernels
from .kernels import MAX_STATE
from .params import PlantParams


class PlantDiverged(ArithmeticError):
    """The plant state left the bound MAX_STATE (or a step's arithmetic failed): the model diverged."""


class CablePlantModel:
    """State, right-hand side and fixed-step integrator of the plant.

    ``state`` is ``[q1, q2, dq1, dq2, th1, th2, dth1, dth2]`` (rad, rad/s; a copy, set it
    whole) and the whole state: a joint is stuck when its velocity is exactly 0.0 and the friction
    needed to hold it is within F_c.
    """

    def __init__(self, params: PlantParams | None = None, fast: ModuleType | None = None) -> None:
        p = self._params = params if params is not None else PlantParams()
        #: the fast form that steps the model: the compiled kernels where they load, else plant_fmu.kernels
        self.fast = load(kernels) if fast is None else fast
        self._P = kernels.constants(p.m1, p.m2, p.l1, p.l2, p.F_v, p.F_c, p.g, p.J, p.D_m, p.k_p, p.k_d,
                                    p.tau_d_amplitude, p.tau_d_frequency)
        # the compiled step takes the constants as a float64 array (the Python form is faster with the tuple)
        self._P_step = self._P if self.fast is kernels else np.array(self._P)
        self._stats = np.zeros(4, dtype=np.int64)
        self._buf = np.zeros(28)  # outputs, state, rejected state (plant_fmu.kernels.step)
        self._outputs = self._buf[:12]
        self._n = int(p.n_substeps)
        self.reset()

    @property
    def state(self) -> list[float]:
        """[q1, q2, dq1, dq2, th1, th2, dth1, dth2] (rad, rad/s), a copy."""
        return self._buf[12:20].tolist()

    @state.setter
    def state(self, x: Sequence[float]) -> None:
        if len(x) != 8:
            raise ValueError(f"a plant state has 8 values (q1, q2, dq1, dq2, th1, th2, dth1, dth2), not {len(x)}")
        self._buf[12:20] = [float(v) for v in x]

    @property
    def params(self) -> PlantParams:
        """The parameters (read-only: the integrator binds them at construction)."""
        return self._params

    def reset(self) -> None:
        """Initial state of the parameters; a joint with dq_0 = 0 is decided by the first step."""
        p = self.params
        self.state = [p.q_0[0], p.q_0[1], p.dq_0[0], p.dq_0[1],
                      p.theta_0[0], p.theta_0[1], p.dtheta_0[0], p.dtheta_0[1]]
        self._stats[:] = 0

    def get_state(self) -> tuple[list[float], list[int]]:
        """(state, friction counters): a copy of everything :meth:`step` changes."""
        return list(self.state), self._stats.tolist()

    def set_state(self, saved: tuple[list[float], list[int]]) -> None:
        """Restore a copy of :meth:`get_state`."""
        self.state = list(saved[0])
        self._stats[:] = saved[1]

    # ------------------------------------------------------------------ model
    def disturbance(self, t: float) -> float:
        """tau_d at time t, the same on both joints (N.m)."""
        p = self.params
        return p.tau_d_amplitude * math.sin(p.tau_d_frequency * t)

    def mass_matrix(self, q2: float) -> tuple[float, float, float]:
        """(M11, M12, M22) of eq. (29) (kg.m2)."""
        p = self.params
        b = p.l1 * p.l2 * p.m2
        c2 = math.cos(q2)
        m22 = p.l2 ** 2 * p.m2
        return m22 + 2.0 * b * c2 + p.l1 ** 2 * (p.m1 + p.m2), m22 + b * c2, m22

    def coriolis(self, q2: float, dq1: float, dq2: float) -> tuple[float, float]:
        """C(q, dq) dq of eq. (30), second row l1 l2 m2 s2 dq1^2 (N.m)."""
        p = self.params
        bs2 = p.l1 * p.l2 * p.m2 * math.sin(q2)
        return -bs2 * dq2 ** 2 - 2.0 * bs2 * dq1 * dq2, bs2 * dq1 ** 2

    def gravity(self, q1: float, q2: float) -> tuple[float, float]:
        """G(q) of eq. (31) (N.m)."""
        p = self.params
        g12 = p.l2 * p.m2 * p.g * math.cos(q1 + q2)
        return g12 + p.l1 * (p.m1 + p.m2) * p.g * math.cos(q1), g12

    def friction(self, dq1: float, dq2: float) -> tuple[float, float]:
        """F(dq) of eq. (32) with sign(0) = 0 (N.m)."""
        p = self.params
        return p.F_v[0] * dq1 + p.F_c[0] * _sign(dq1), p.F_v[1] * dq2 + p.F_c[1] * _sign(dq2)

    def joint_torque(self, x: Sequence[float]) -> tuple[float, float]:
        """tau_j of eq. (3) at state x (N.m)."""
        p = self.params
        return (p.k_p[0] * (x[4] - x[0]) + p.k_d[0] * (x[6] - x[2]),
                p.k_p[1] * (x[5] - x[1]) + p.k_d[1] * (x[7] - x[3]))

    def derivatives(self, t: float, x: Sequence[float], tau1: float, tau2: float) -> tuple[float, ...]:
        """dx/dt of eqs. (1)-(3) at time t, state x, motor torque (tau1, tau2).

        This is the smooth model, eq. (32) with sign(0) = 0. The integrator follows it
        wherever no velocity is zero; at a zero velocity it applies the stick-slip law
        (:meth:`friction_modes`).
        """
        p = self.params
        q1, q2, dq1, dq2, th1, th2, dth1, dth2 = x
        m11, m12, m22 = self.mass_matrix(q2)
        c1, c2 = self.coriolis(q2, dq1, dq2)
        g1, g2 = self.gravity(q1, q2)
        f1, f2 = self.friction(dq1, dq2)
        tj1, tj2 = self.joint_torque(x)
        td = self.disturbance(t)
        r1 = tj1 - c1 - g1 - f1 - td  # eq. (2): M ddq = r
        r2 = tj2 - c2 - g2 - f2 - td
        det = m11 * m22 - m12 * m12
        return (dq1, dq2, (m22 * r1 - m12 * r2) / det, (m11 * r2 - m12 * r1) / det, dth1, dth2,
                (tau1 - p.D_m[0] * dth1 - tj1) / p.J[0], (tau2 - p.D_m[1] * dth2 - tj2) / p.J[1])

    def energy(self, x: Sequence[float] | None = None) -> float:
        """Total mechanical energy at state x (default: the current one): kinetic, spring, gravity (J).

        Gravity potential V(q) = l1 (m1 + m2) g sin(q1) + l2 m2 g sin(q1 + q2), dV/dq = G(q).
        """
        p = self.params
        q1, q2, dq1, dq2, th1, th2, dth1, dth2 = self.state if x is None else x
        m11, m12, m22 = self.mass_matrix(q2)
        kin_link = 0.5 * (m11 * dq1 * dq1 + 2.0 * m12 * dq1 * dq2 + m22 * dq2 * dq2)
        kin_motor = 0.5 * (p.J[0] * dth1 * dth1 + p.J[1] * dth2 * dth2)
        spring = 0.5 * (p.k_p[0] * (th1 - q1) ** 2 + p.k_p[1] * (th2 - q2) ** 2)
        grav = p.l1 * (p.m1 + p.m2) * p.g * math.sin(q1) + p.l2 * p.m2 * p.g * math.sin(q1 + q2)
        return kin_link + kin_motor + spring + grav

    # ------------------------------------------------------------ integrator
    def friction_modes(self, t: float, x: Sequence[float] | None = None) -> tuple[int, int]:
        """Friction mode per joint at state x (default: the current one) and time t.

        +1 / -1: slipping in that direction (sign of dq, or at dq = 0 the direction
        the joint breaks loose in); 0: stuck (dq = 0 and |F_req| <= F_c).
        """
        s1, s2 = kernels.modes(self._P, t, tuple(self.state if x is None else x))
        return int(s1), int(s2)

    @property
    def friction_stats(self) -> dict[str, int]:
        """Counters since reset(): sub-steps on the event path, stops, releases, fallbacks."""
        s = self._stats
        return {"event_path_substeps": int(s[0]), "stops": int(s[1]), "releases": int(s[2]), "fallbacks": int(s[3])}

    def step(self, t: float, h: float, tau1: float, tau2: float) -> list[float]:
        """Advance the state from t to t + h with tau held (RK4, n_substeps, stick-slip); the outputs at t + h."""
        try:
            status = self.fast.step(self._P_step, t, h, tau1, tau2, self._n, self._stats, self._buf)
        except (ArithmeticError, ValueError) as exc:  # an overflow or a math domain error inside the step
            raise PlantDiverged(f"the plant diverged in the step from t = {t:.6g} s (tau = {tau1!r}, {tau2!r} N.m): "
                                f"{type(exc).__name__}: {exc}") from None
        if status:
            raise PlantDiverged(
                f"the plant diverged in the step from t = {t:.6g} s (tau = {tau1!r}, {tau2!r} N.m): plant state is "
                f"not finite or beyond |q|, |dq|, |theta|, |dtheta| <= {MAX_STATE:g} rad, rad/s: "
                f"{self._buf[20:28].tolist()!r}")
        return self._outputs.tolist()

    def outputs(self, t: float) -> list[float]:
        """[q1, q2, dq1, dq2, ddq1, ddq2, th1, th2, dth1, dth2, tau_j1, tau_j2] at time t (what :meth:`step` returns).

        ddq is the stick-slip acceleration (0.0 for a stuck joint); it does not depend on tau.
        """
        self.fast.outputs(self._P_step, t, self._buf)
        return self._outputs.tolist()


def _sign(v: float) -> float:
    return 1.0 if v > 0.0 else (-1.0 if v < 0.0 else 0.0)
