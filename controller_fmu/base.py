"""The interface every control law implements (FMI-free).

A law is a sampled-data system with sample period ``h``. At each sample t_k:

- ``evaluate(x)`` returns the outputs (torque first, then diagnostics) from the
  committed state (memory up to t_{k-1}) and the inputs ``x`` at t_k, in
  :data:`INPUT_NAMES` order. It leaves the state unchanged, so it may be called
  any number of times per sample.
- ``commit()`` advances the state by one sample with the inputs of the last
  ``evaluate``; it raises :class:`RuntimeError` if no ``evaluate`` preceded it.

The outputs are thus an algebraic function of (state, inputs), as the FMUs'
ModelStructure declares. A law implements ``reset``, ``outputs`` (the outputs of
inputs given as :func:`input_tuple`) and, if it has memory, ``advance`` (the step
``commit`` takes); ``evaluate`` and ``commit`` keep the call order. The built-in
laws' per-sample arithmetic is their fast form in :mod:`.kernels`, over the law's
parameter, state and pending-state vectors.

A module that defines a law registers it for the master with a module attribute
``CONTROLLERS``, a tuple of :class:`ControllerSpec` (a law run with two parameter
presets is registered twice); a controller from another package registers the same
tuple through the entry point group ``cable_cosim.controllers``.
"""
from __future__ import annotations

import copy
import dataclasses
from abc import ABC, abstractmethod
from collections.abc import Sequence
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

from fmu_support.compiled import load

from . import kernels

# (base name, description, unit); FMI names are base[1], base[2].
INPUTS: tuple[tuple[str, str, str], ...] = (
    ("qd", "desired link position", "rad"),
    ("dqd", "desired link velocity", "rad/s"),
    ("ddqd", "desired link acceleration", "rad/s2"),
    ("q", "measured link position", "rad"),
    ("dq", "measured link velocity", "rad/s"),
    ("tau_delayed", "TDE: motor torque tau(t-L), the torque applied over [t-L, t-L+h]", "N.m"),
    ("ddq_delayed", "TDE: link acceleration at t-L, (dq(t-L+h) - dq(t-L)) / h", "rad/s2"),
)


def vector_names(specs: Sequence[tuple[str, str, str]]) -> tuple[str, ...]:
    """Flat 1-based names, joint index fastest: ('qd[1]', 'qd[2]', 'dqd[1]', ...)."""
    return tuple(f"{base}[{i}]" for base, _, _ in specs for i in (1, 2))


INPUT_NAMES = vector_names(INPUTS)
N_INPUTS = len(INPUT_NAMES)


def input_tuple(x: Sequence[float]) -> tuple[float, ...]:
    """x as the compiled kernels take it: a tuple of the 14 inputs (they do not check what they are given)."""
    xs = tuple(x)
    if len(xs) != N_INPUTS:
        raise ValueError(f"{len(xs)} inputs given for the {N_INPUTS} of {', '.join(INPUT_NAMES)}")
    return xs


class ControlLaw(ABC):
    """Base class of the control laws; see the module docstring for the contract."""

    #: short identifier used by the master's --controller option
    name: str = ""
    #: (base, description, unit) of the outputs; the first must be the torque "tau"
    OUTPUTS: tuple[tuple[str, str, str], ...] = ()
    #: the frozen parameter dataclass of this law
    Params: type = object

    def __init__(self, params: Any = None, sample_period: float = 1e-3, fast: ModuleType | None = None) -> None:
        if not (isinstance(sample_period, (int, float)) and 0.0 < sample_period < float("inf")):
            raise ValueError(f"controller parameter sample_period = {sample_period!r} is not allowed: "
                             "must be finite and > 0")
        self.params = params if params is not None else self.Params()
        self.h = float(sample_period)
        #: the fast form the law runs: the compiled kernels where they load, else controller_fmu.kernels
        self.fast = load(kernels) if fast is None else fast
        self.reset()

    def vector(self, values: Sequence[float]) -> Any:
        """``values`` as the fast form takes a vector: a float64 array when compiled, else a list of floats."""
        if self.fast is kernels:
            return [float(v) for v in values]
        return np.array(values, dtype=np.float64)

    def get_state(self) -> dict[str, Any]:
        """The state as plain data (a copy): every attribute but ``params`` and ``fast``."""
        return {n: copy.deepcopy(v) for n, v in vars(self).items() if n not in ("params", "fast")}

    def set_state(self, state: dict[str, Any]) -> None:
        """Restore a state of :meth:`get_state`, saved by either form: its vectors become this form's."""
        for n, v in state.items():
            setattr(self, n, self.vector(v) if isinstance(getattr(self, n), (list, np.ndarray)) else copy.deepcopy(v))

    @classmethod
    def output_names(cls) -> tuple[str, ...]:
        return vector_names(cls.OUTPUTS)

    @classmethod
    def feedthrough(cls) -> dict[str, tuple[str, ...]]:
        """Input bases each output base depends on directly, for the same joint (the gains are diagonal).

        The default is every input; a law that ignores some inputs overrides it.
        """
        every = tuple(base for base, _, _ in INPUTS)
        return {base: every for base, _, _ in cls.OUTPUTS}

    @abstractmethod
    def reset(self) -> None:
        """Return to the state at t = 0 (empty memory)."""

    @abstractmethod
    def outputs(self, x: Sequence[float]) -> Sequence[float]:
        """Outputs (in output_names() order) for inputs x at this sample, the state unchanged.

        ``x`` holds the inputs in INPUT_NAMES order as the fast form takes them: a list of
        floats for the Python form, a tuple (:func:`input_tuple`) for the compiled one.
        """

    def advance(self) -> None:
        """Advance the state by one sample with the inputs of the last ``outputs`` call (no memory: nothing)."""
        return None

    def evaluate(self, x: Sequence[float]) -> list[float]:
        """Outputs (in output_names() order) for inputs x (in INPUT_NAMES order)."""
        out = self.outputs(x if self.fast is kernels else input_tuple(x))
        self._evaluated = True
        return list(out)

    def commit(self) -> None:
        """Advance the state by one sample using the last evaluated inputs."""
        if not getattr(self, "_evaluated", False):
            raise RuntimeError(f"{type(self).__name__}.commit() called before evaluate() for this sample")
        self.advance()
        self._evaluated = False


@dataclasses.dataclass(frozen=True)
class ControllerSpec:
    """A controller the master can run: a law, its parameter preset and its FMU.

    Registered by the law's module (``CONTROLLERS = (ControllerSpec(...),)``) or by a plugin
    package through the entry point group ``cable_cosim.controllers``.
    """

    #: the --controller value, e.g. "pid1": lower case, digits and underscores
    name: str
    #: the FMI-free law
    law: type[ControlLaw]
    #: for figures, tables and reports, e.g. "PID 1"
    label: str
    #: the model identifier of its FMU (fmus/<fmu>.fmu); controllers that share an FMU share its wrapper
    fmu: str
    #: the FMU's PythonFMU wrapper script, a ``*_fmu.py`` file of the law's package
    wrapper: Path
    #: the parameter set it runs with before any override (None: ``law.Params()``, the FMU's defaults)
    params: Any = None
    #: its place in tables and legends (the paper's controllers come first, in Table 1's order)
    order: int = 1000
    #: (colour, matplotlib line style) in every figure; None: the next free style of the palette
    style: tuple[str, Any] | None = None
    #: the FMI 3.0 FMU's PythonFMU3 wrapper script; None: ``<wrapper's name>3.py`` beside ``wrapper``, if it exists
    wrapper3: Path | None = None

    def wrapper_for(self, fmi_version: int) -> Path | None:
        """The FMU wrapper script for FMI ``fmi_version`` (2 or 3); None when the controller has no such wrapper."""
        if fmi_version == 2:
            return Path(self.wrapper)
        script = Path(self.wrapper3) if self.wrapper3 is not None else Path(self.wrapper).with_suffix("").with_name(
            Path(self.wrapper).stem + "3.py")
        return script if script.is_file() else None

    def default_params(self) -> Any:
        """The parameter set this controller runs with before any --set override."""
        return self.params if self.params is not None else self.law.Params()
