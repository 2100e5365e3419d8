"""Toy FMU classes over fmu_support's blocks, instantiated in this process (as master.builder.fmus's ``_slave`` does).

- :class:`Summer`: a sampled-data block with a closed form. State s (per joint), inputs u and
  v, parameters ``k[1]``, ``k[2]`` (gains > 0), ``n`` and ``sample_period``. Sample k:
  y = s_k + k u_k (depends on u), s = s_k (state only, declares no input);
  commit: s_{k+1} = s_k + k u_k. So s_K = k (u_0 + ... + u_{K-1}). v feeds no output.
- :class:`Integrator`: a continuous block with a closed form: z' = u (z(t + dt) = z(t) + u dt),
  output ``time[i]`` = the block's time; parameter ``z0`` (z at the start), ``rate`` (> 0).
"""
from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

from pythonfmu import Fmi2Slave

from fmu_support.continuous import ContinuousBlock
from fmu_support.paramspec import param, replace_flat, validate_fields
from fmu_support.sampled import SampledBlock
from fmu_support.slave import BlockMethods


@dataclasses.dataclass(frozen=True)
class Gains:
    k: tuple[float, float] = param((1.0, 2.0), "gain", "1/s", "pos")
    n: int = param(3, "a count", "1", "int_pos")

    def __post_init__(self) -> None:
        validate_fields(self, "summer")


class SummerBlock(SampledBlock):
    OWNER = "summer"

    def __init__(self, slave: Fmi2Slave) -> None:
        super().__init__(slave, description="a toy sampled-data block")
        self.defaults = Gains()
        self.params = self.add_parameters(self.defaults)
        self.add_sample_period("sample period h")
        self.add_inputs((("u", "input summed", "N"), ("v", "input nothing reads", "m")))
        self.add_outputs((("y", "s + k u", "N"), ("s", "the sum so far", "N")),
                         lambda base, i: [f"u[{i}]"] if base == "y" else [])
        self.reset()

    def build(self) -> None:
        self.gains = replace_flat(self.defaults, self.params, "summer")
        self.s = [0.0, 0.0]

    def outputs(self) -> Sequence[float]:
        (k1, k2), (u1, u2) = self.gains.k, self.x[:2]
        return [self.s[0] + k1 * u1, self.s[1] + k2 * u2, self.s[0], self.s[1]]

    def commit(self) -> None:
        (k1, k2), (u1, u2) = self.gains.k, self.x[:2]
        self.s = [self.s[0] + k1 * u1, self.s[1] + k2 * u2]

    def model_state(self) -> Any:
        return list(self.s)

    def set_model_state(self, state: Any) -> None:
        self.build()
        self.s = list(state)


class Summer(BlockMethods, Fmi2Slave):

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.block = SummerBlock(self)


class IntegratorBlock(ContinuousBlock):

    def __init__(self, slave: Fmi2Slave) -> None:
        super().__init__(slave)
        self.add_parameter("z0", 0.0, "z at the start time", "m")
        self.add_parameter("rate", 1.0, "a positive rate", "1/s")
        self.add_inputs((("u", "slope of z", "m/s"),))
        self.add_outputs((("z", "the integral of u", "m"), ("time", "the block's time", "s")), lambda b, i: [])
        self.build()
        self.evaluate()

    def build(self) -> None:
        if not self.parameters["rate"] > 0.0:
            raise ValueError(f"rate = {self.parameters['rate']!r} is not allowed: must be > 0")
        self.z = [float(self.parameters["z0"])] * 2

    def evaluate(self) -> None:
        self.y[:] = [self.z[0], self.z[1], self.t, self.t]

    def model_state(self) -> Any:
        return list(self.z)

    def set_model_state(self, state: Any) -> None:
        self.z = list(state)

    def advance(self, current_time: float, step_size: float) -> None:
        t, h = self.grid.snap(current_time, step_size)
        self.z = [self.z[0] + self.x[0] * h, self.z[1] + self.x[1] * h]
        self.t = t + h
        self.evaluate()


class Integrator(BlockMethods, Fmi2Slave):

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.block = IntegratorBlock(self)


class Driver:
    """A slave driven by its FMI methods with variable names, as the FMI library calls them."""

    def __init__(self, cls: type, stop: float | None = None, start: dict[str, float] | None = None) -> None:
        self.slave = cls(instance_name="test")
        self.vr = {v.name: v.value_reference for v in self.slave.vars.values()}
        self.slave.setup_experiment(0.0, stop, None)
        self.slave.enter_initialization_mode()
        for name, value in (start or {}).items():
            setter = self.slave.set_integer if isinstance(value, int) else self.slave.set_real
            setter([self.vr[name]], [value])

    @property
    def block(self) -> Any:
        return self.slave.block

    def init(self) -> Driver:
        self.slave.exit_initialization_mode()
        return self

    def set(self, **values: float) -> None:
        names = [n.replace("_", "[") + "]" for n in values]  # u_1 -> u[1]
        self.slave.set_real([self.vr[n] for n in names], list(values.values()))

    def get(self, *names: str) -> list[float]:
        return self.slave.get_real([self.vr[n] for n in names])

    def step(self, t: float, h: float) -> bool:
        return self.slave.do_step(t, h)
