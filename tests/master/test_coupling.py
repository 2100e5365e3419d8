"""The couplings' exchange order and timing, on stand-in FMUs that log every call."""
from __future__ import annotations

import ctypes
import math

import numpy as np
import pytest

from controller_fmu.base import INPUT_NAMES
from master.config import COUPLINGS
from master.cosim import PLANT_OUTPUTS, TDE_OUTPUTS
from master.coupling import STEPS, ClosedLoop, Divergence, dependency_order, plant_divergence
from signal_fmu.reference import REFERENCE_OUTPUTS
from signal_fmu.tde_buffer import TdeBuffer

H = 1e-3
COLUMNS = (["time"] + [f"reference.{c}" for c in REFERENCE_OUTPUTS] + [f"plant.{c}" for c in PLANT_OUTPUTS]
           + [f"tde.{c}" for c in TDE_OUTPUTS] + ["controller.tau[1]", "controller.tau[2]"])


class Port:
    def __init__(self, fmu: Fmu, names: list[str]) -> None:
        self.fmu, self.names = fmu, names

    def read_into(self, address: int) -> None:
        values = [self.fmu.values[n] for n in self.names]
        ctypes.memmove(address, (ctypes.c_double * len(values))(*values), 8 * len(values))
        self.fmu.log.append((self.fmu.name, "get", tuple(values)))

    def write_from(self, address: int) -> None:
        self.write_joined(memoryview((ctypes.c_double * len(self.names)).from_address(address)).cast("B").cast("d"), ())

    def write_joined(self, head: memoryview, tail: tuple[float, ...]) -> None:
        values = tuple(head.tolist()) + tuple(tail)
        self.fmu.set(dict(zip(self.names, values, strict=True)))
        self.fmu.log.append((self.fmu.name, "set", values))


class Fmu:
    """Plant: q[1] = 1 + 0.5 k and dq[1] = 0.25 k^2 after k steps. Controller: its outputs are
    computed when inputs are set (held until the next set): tau = (number of sets, q[1])."""

    def __init__(self, name: str, log: list) -> None:
        self.name, self.log = name, log
        self.values: dict[str, float] = dict.fromkeys(PLANT_OUTPUTS + INPUT_NAMES + ("tau[1]", "tau[2]"), 0.0)
        self.steps = self.sets = 0
        if name == "plant":
            self.values["q[1]"] = 1.0

    def real_port(self, names):
        return Port(self, list(names))

    def set(self, values: dict[str, float]) -> None:
        self.values.update(values)
        if self.name == "controller":
            self.sets += 1
            self.values.update({"tau[1]": float(self.sets), "tau[2]": self.values["q[1]"]})

    def do_step(self, t: float, h: float) -> None:
        self.log.append((self.name, "step", t))
        self.steps += 1
        if self.name == "plant":
            self.values.update({"q[1]": 1.0 + 0.5 * self.steps, "dq[1]": 0.25 * self.steps ** 2})


def run_loop(coupling: str, n: int = 3):
    log: list = []
    data = np.full((n + 1, len(COLUMNS)), np.nan)
    data[:, 0] = np.arange(n + 1) * H
    data[:, 1:7] = 0.0
    loop = ClosedLoop(Fmu("plant", log), Fmu("controller", log), TdeBuffer(1, H), data, COLUMNS, H, 100.0)
    for k in range(n + 1):
        STEPS[coupling](loop, k)
    return log, data


def kinds(log):
    return [f"{who} {what}" for who, what, _ in log]


def test_gauss_seidel_order_and_the_sample_of_the_same_instant():
    log, data = run_loop("gauss-seidel")
    one = ["plant get", "controller set", "controller get", "plant set", "controller step", "plant step"]
    assert kinds(log) == 3 * one + one[:3]  # the last row is evaluated, not stepped
    sets = [v for who, what, v in log if who == "controller" and what == "set"]
    assert [s[6] for s in sets] == [1.0, 1.5, 2.0, 2.5]  # q_k
    assert list(data[:, COLUMNS.index("controller.tau[2]")]) == [1.0, 1.5, 2.0, 2.5]  # tau_k from q_k
    assert sets[2][10] == data[1, COLUMNS.index("controller.tau[1]")]  # tau_delayed at t_2: tau_1


def test_jacobi_order_with_the_initial_exchange_and_one_exchange_late_tde():
    log, data = run_loop("jacobi")
    one = ["plant get", "controller get", "controller set", "plant set", "controller step", "plant step"]
    first = ["plant get", "controller set"] + one[1:]  # with the initial exchange
    assert kinds(log) == first + 2 * one + one[:2]
    sets = [v for who, what, v in log if who == "controller" and what == "set"]
    assert sets[0] == sets[1]  # the initial exchange and the inputs of the step at t_0: (r_0, y_0, 0)
    assert all(v == 0.0 for v in sets[0][10:])
    tde = [tuple(data[k, COLUMNS.index("tde.tau_delayed[1]"):][:4]) for k in range(4)]
    buf = TdeBuffer(1, H)
    delayed = []
    for k in range(4):
        buf.push_dq(k, data[k, COLUMNS.index("plant.dq[1]")], 0.0)
        delayed.append(buf.delayed(k))
        buf.push_tau(k, *data[k, COLUMNS.index("controller.tau[1]"):][:2])
    assert tde == [(0.0, 0.0, 0.0, 0.0)] + delayed[:3]  # delayed(k - 1)
    assert list(data[:, COLUMNS.index("controller.tau[2]")]) == [1.0, 1.0, 1.5, 2.0]  # tau_0, then one step late


@pytest.mark.parametrize("coupling", list(STEPS))
def test_divergence_is_raised_at_the_row_it_is_seen(coupling):
    log: list = []
    data = np.zeros((3, len(COLUMNS)))
    loop = ClosedLoop(Fmu("plant", log), Fmu("controller", log), TdeBuffer(1, H), data, COLUMNS, H, 1.25)
    STEPS[coupling](loop, 0)
    with pytest.raises(Divergence, match=r"the plant diverged at t = 0.001 s"):
        STEPS[coupling](loop, 1)


@pytest.mark.parametrize("y, tau, message, variable", [
    ((1.5, 0.0, 0.0, 0.0), (1.0, 1.0), "the plant diverged at t = 0.002 s: joint 1 q = 1.5 rad, beyond the limit "
                                       "|q| < 1.25 rad", "plant.q[1]"),
    ((0.0, -2.0, 0.0, 0.0), (1.0, 1.0), "the plant diverged at t = 0.002 s: joint 2 q = -2 rad, beyond the limit "
                                        "|q| < 1.25 rad", "plant.q[2]"),
    ((0.0, 0.0, 0.0, float("nan")), (1.0, 1.0), "the plant diverged at t = 0.002 s: joint 2 dq = nan rad/s, not "
                                                "finite", "plant.dq[2]"),
    ((0.0, 0.0, 0.0, 0.0), (float("inf"), 1.0), "the controller's torque is not finite at t = 0.002 s: joint 1 tau "
                                                "= inf N.m, not finite", "controller.tau[1]"),
])
def test_a_divergence_is_one_short_line_with_the_state_in_its_details(y, tau, message, variable):
    data = np.zeros((3, len(COLUMNS)))
    loop = ClosedLoop(Fmu("plant", []), Fmu("controller", []), TdeBuffer(1, H), data, COLUMNS, H, 1.25)
    with pytest.raises(Divergence) as exc:
        loop.check(2, y, tau)
    assert str(exc.value) == message
    details = exc.value.details
    assert details["t"] == 2 * H and details["variable"] == variable
    expected = {"plant.q[1]": y[0], "plant.q[2]": y[1], "plant.dq[1]": y[2], "plant.dq[2]": y[3],
                "controller.tau[1]": tau[0], "controller.tau[2]": tau[1]}
    assert {k: repr(v) for k, v in details["state"].items()} == {k: repr(v) for k, v in expected.items()}  # nan too
    loop.check(2, (1.2, -1.2, 1e300, -1e300), (1e300, -1e300))  # inside the limits: no divergence


def test_the_plants_divergence_names_the_first_state_beyond_its_bound():
    reason = ("plant: do_step raised PlantDiverged: the plant diverged in the step from t = 0.004 s (tau = "
              "-69572065.6, 551403960.1 N.m): plant state is not finite or beyond |q|, |dq|, |theta|, |dtheta| <= "
              "1e+09 rad, rad/s: [-758.7, 2777.1, -38403822518.5, 78390367251.3, -20.3, 959.1, -178719.4, nan]")
    d = plant_divergence(reason, 0.004)
    assert str(d) == ("the plant diverged in the step from t = 0.004 s: joint 1 dq = -3.84e+10 rad/s, beyond the "
                      "plant's bound |dq| <= 1e+09 rad/s")
    assert d.details["variable"] == "plant.dq[1]" and d.details["value"] == -38403822518.5
    state = d.details["state"]
    assert list(state)[:8] == ["plant.q[1]", "plant.q[2]", "plant.dq[1]", "plant.dq[2]", "plant.theta[1]",
                               "plant.theta[2]", "plant.dtheta[1]", "plant.dtheta[2]"]
    assert state["plant.theta[2]"] == 959.1 and math.isnan(state["plant.dtheta[2]"])
    assert (state["controller.tau[1]"], state["controller.tau[2]"]) == (-69572065.6, 551403960.1)


def test_every_coupling_has_a_step():
    assert tuple(STEPS) == COUPLINGS


def test_dependency_order_reads_independent_outputs_first_and_refuses_an_algebraic_loop():
    order = dependency_order({"b": ["u"], "a": ["x"]}, {"a": {"y": []}, "b": {"z": ["u"]}},
                             [("a", "y", "b", "u"), ("b", "z", "a", "x")])
    assert order == [("get", ("a", "y")), ("set", ("b", "u")), ("get", ("b", "z")), ("set", ("a", "x"))]
    with pytest.raises(ValueError, match="algebraic loop"):
        dependency_order({"b": ["u"], "a": ["x"]}, {"a": {"y": ["x"]}, "b": {"z": ["u"]}},
                         [("a", "y", "b", "u"), ("b", "z", "a", "x")])
