"""Generic PythonFMU mapping for a :class:`controller_fmu.base.ControlLaw`.

Each controller FMU's script defines ``class X(Fmi2Slave)`` (PythonFMU's C
loader requires the literal base ``Fmi2Slave``), calls :func:`setup` in its
constructor and binds :func:`exit_initialization_mode` and :func:`do_step`.
(Assigning module-level functions as the class's methods instead, to shorten the
wrappers, made the second instantiation of the same FMU in a process crash inside
PythonFMU's loader; the wrappers keep explicit methods.)

Exchange semantics (a sampled-data controller with sample period h):

- Outputs are an algebraic function of the committed state and the current
  inputs. Reading an output after inputs were set evaluates the law for those
  inputs (direct feedthrough, as ModelStructure declares), so a Gauss-Seidel
  master that sets the inputs at t_k and reads ``tau`` gets tau_k at once.
- ``doStep(t_k, h)`` samples the inputs present at t_k (evaluating them if no
  output was read since they were set), then commits the law's memory to
  t_{k+1}. The outputs keep the values of t_k (they are held over the step)
  until new inputs are set, so a Jacobi master that reads outputs after the
  step receives tau_k for the next interval: exactly one step of delay.
- The communication step must equal the parameter ``sample_period``.
"""
from __future__ import annotations

import math

from fmu_support.paramspec import replace_flat
from fmu_support.slave import (
    init_support,
    install_fast_access,
    register_inputs,
    register_outputs,
    register_parameters,
    register_scalar_parameter,
    report_error,
    step_matches,
)

from .base import INPUT_NAMES, INPUTS


def setup(slave, law_cls) -> None:
    init_support(slave)
    slave._law_cls = law_cls
    slave._defaults = law_cls.Params()
    slave._par = register_parameters(slave, slave._defaults)
    register_scalar_parameter(
        slave, slave._par, "sample_period", 1e-3,
        "sample period h of the discrete control law; the communication step must equal it; allowed: > 0", "s")
    slave._x = [0.0] * len(INPUTS) * 2
    slave._dirty = True  # inputs changed since the outputs were last evaluated
    slave._pending = True  # the current sample has not been evaluated yet
    slave._law = law_cls(slave._defaults, 1e-3)
    slave._y = [0.0] * (2 * len(law_cls.OUTPUTS))

    def on_set():
        slave._dirty = True
        slave._pending = True

    def refresh():
        if slave._dirty:
            _evaluate(slave)

    def get_output(k):
        refresh()
        return slave._y[k]

    feed = law_cls.feedthrough()
    register_inputs(slave, INPUTS, slave._x, on_set)
    register_outputs(slave, law_cls.OUTPUTS, get_output,
                     lambda base, i: [f"{b}[{i}]" for b in feed[base]], values=slave._y, refresh=refresh)
    install_fast_access(slave)
    title = law_cls.__doc__.strip().splitlines()[0] if law_cls.__doc__ else law_cls.name
    slave.description = title.split("; see ")[0]


def _evaluate(slave) -> None:
    if slave.fmi_error is not None:
        return
    x = slave._x
    if not all(map(math.isfinite, x)):
        bad = [f"{n} = {v!r}" for n, v in zip(INPUT_NAMES, x) if not math.isfinite(v)]
        report_error(slave, "evaluating the control law", ValueError(
            f"input {', '.join(bad)} is not allowed: inputs must be finite"))
        slave._dirty = False
        slave._pending = False
        return
    try:
        slave._y[:] = slave._law.evaluate(slave._x)
    except Exception as exc:
        report_error(slave, "evaluating the control law", exc)
    slave._dirty = False
    slave._pending = False


def exit_initialization_mode(slave) -> None:
    try:
        params = replace_flat(slave._defaults, {k: v for k, v in slave._par.items() if k != "sample_period"},
                              "controller")
        slave._law = slave._law_cls(params, slave._par["sample_period"])
        slave._dirty = True
        slave._pending = True
    except Exception as exc:  # reported through the FMI logger; doStep then fails
        report_error(slave, "exitInitializationMode", exc)


def do_step(slave, current_time, step_size) -> bool:
    if slave.fmi_error is not None:
        return False
    if not step_matches(slave, step_size, slave._law.h, "controller"):
        return False
    if slave._pending:
        _evaluate(slave)
        if slave.fmi_error is not None:
            return False
    try:
        slave._law.commit()
    except Exception as exc:
        return report_error(slave, f"doStep at t = {current_time!r} s", exc)
    slave._pending = True
    slave._dirty = False
    return True
