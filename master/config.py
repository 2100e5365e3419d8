"""The specification of one run: :class:`RunSpec`, validated once, when it is made.

A RunSpec names the controller, the reference scenario, the stop time, the communication
step h, the TDE delay L = n h, the coupling and the parameter overrides (``--set`` names:
``plant.m2``, ``controller.K_p[1]``, ``reference.period[1]``). Making one checks every value
and resolves the three parameter sets (plant, controller, reference); an error is a
:class:`master.errors.ConfigError` whose one line names the setting, its value and what is
allowed. The spec is frozen: run, compare, study and tune pass it around, a Dask worker gets
it as it is, and :meth:`RunSpec.to_dict` and :attr:`RunSpec.run_id` identify the run.

An override's value may be a number or the text of ``--set``; it is typed and range-checked
by the parameter's own spec (:func:`fmu_support.paramspec.replace_flat`).
"""
from __future__ import annotations

import dataclasses
import difflib
import hashlib
import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from controller_fmu.base import ControllerSpec
from fmu_support.paramspec import FlatParam, ParameterError, flat_dict, flatten, replace_flat
from plant_fmu.params import PlantParams
from signal_fmu.reference import SCENARIO_CODES, SCENARIOS

from .errors import ConfigError
from .registry import choices_hint, controllers, get_controller

COUPLINGS = ("gauss-seidel", "jacobi", "dependency")
#: the FMI versions of the FMUs a run can use (master.builder.layout.FMI_VERSIONS)
FMI_VERSIONS = (2, 3)
COMPONENTS = ("plant", "controller", "reference")
MAX_STEPS = 50_000_000
#: the folder of the FMUs, where the commands build them if they are missing or stale
FMU_DIR = "fmus"


@dataclasses.dataclass(frozen=True)
class RunSpec:
    """One closed-loop run: the settings of ``cable-cosim run``, checked and resolved when made.

    Raises :class:`ConfigError` for any value that is not allowed. ``overrides`` maps ``--set``
    names to numbers (or their text); the spec keeps them typed (int for an integer parameter), in
    a dict that is not to be changed.
    The resolved parameter sets are ``plant``, ``controller_params`` and ``reference``, and the
    registered controller is ``controller_spec``.
    """

    controller: str = "pid_fontsm"
    scenario: str = "sine"
    stop_time: float = 20.0  # s
    step: float = 1e-3  # s, the communication step h (= the controller's sample period)
    tde_delay_steps: int = 1  # L = n h
    coupling: str = "gauss-seidel"
    overrides: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    divergence_limit: float = 100.0  # rad; |q_i| beyond it stops the run
    fmi_version: int = 2  # the FMUs that run: FMI 2.0 (fmus/) or FMI 3.0 (fmus/fmi3/)

    controller_spec: ControllerSpec = dataclasses.field(init=False, repr=False, compare=False)
    plant: PlantParams = dataclasses.field(init=False, repr=False, compare=False)
    controller_params: Any = dataclasses.field(init=False, repr=False, compare=False)
    reference: Any = dataclasses.field(init=False, repr=False, compare=False)

    def __hash__(self) -> int:
        return hash(self.run_id)

    def __post_init__(self) -> None:
        _positive("step", self.step)
        _positive("stop-time", self.stop_time)
        _positive("divergence-limit", self.divergence_limit)
        n = self.stop_time / self.step
        if abs(n - round(n)) > 1e-9 * max(1.0, n):
            raise ConfigError(f"stop-time = {self.stop_time!r} is not allowed: must be a whole number of steps "
                              f"(step = {self.step!r} s)")
        if round(n) > MAX_STEPS:
            raise ConfigError(f"stop-time = {self.stop_time!r} is not allowed: more than {MAX_STEPS:.0e} steps")
        delay = self.tde_delay_steps
        if isinstance(delay, bool) or not isinstance(delay, int) or delay < 1:
            raise ConfigError(f"tde-delay-steps = {delay!r} is not allowed: must be an integer >= 1")
        if delay >= round(n):
            raise ConfigError(f"tde-delay-steps = {delay!r} is not allowed: must be smaller than the number of "
                              f"steps ({round(n)})")
        check_fmi_version(self.fmi_version)
        if self.coupling not in COUPLINGS:
            raise ConfigError(f"coupling = {self.coupling!r} is not allowed: {choices_hint(self.coupling, COUPLINGS)}")
        if self.scenario not in SCENARIOS:
            raise ConfigError(f"scenario = {self.scenario!r} is not allowed: "
                              f"{choices_hint(str(self.scenario), SCENARIOS)}")
        entry = get_controller(self.controller)
        if self.fmi_version != 2 and entry.wrapper_for(self.fmi_version) is None:
            wrapper = Path(entry.wrapper)
            raise ConfigError(f"fmi = {self.fmi_version} is not allowed for controller {self.controller}: it has no "
                              f"FMI {self.fmi_version}.0 wrapper (ControllerSpec.wrapper3, or {wrapper.stem}3.py "
                              f"beside {wrapper.name}); choose fmi = 2")
        groups: dict[str, dict[str, Any]] = {c: {} for c in COMPONENTS}
        for key, value in self.overrides.items():
            comp, _, name = key.partition(".")
            if comp not in groups or not name:
                raise ConfigError(f"--set {key}: the name must be COMPONENT.VARIABLE with COMPONENT one of "
                                  f"{', '.join(COMPONENTS)} (e.g. plant.m2, controller.K_p[1])")
            groups[comp][name] = value
        if "sample_period" in groups["controller"]:
            raise ConfigError("--set controller.sample_period is not allowed: it is set from --step")
        defaults = {"plant": PlantParams(), "controller": entry.default_params(),
                    "reference": SCENARIOS[self.scenario]()}
        for comp, values in groups.items():
            for name in values:
                _check_name(comp, name, defaults[comp], self, entry)
        try:
            resolved = {comp: replace_flat(defaults[comp], groups[comp], comp) for comp in COMPONENTS}
        except ParameterError as exc:
            raise ConfigError(str(exc)) from None
        typed = {f"{comp}.{name}": flat_dict(resolved[comp])[name] for comp in COMPONENTS for name in groups[comp]}
        set_ = object.__setattr__
        set_(self, "step", float(self.step))
        set_(self, "stop_time", float(self.stop_time))
        set_(self, "divergence_limit", float(self.divergence_limit))
        set_(self, "overrides", {k: typed[k] for k in self.overrides})
        set_(self, "controller_spec", entry)
        set_(self, "plant", resolved["plant"])
        set_(self, "controller_params", resolved["controller"])
        set_(self, "reference", resolved["reference"])

    # ------------------------------------------------------------------ identity
    def to_dict(self) -> dict[str, Any]:
        """The run's configuration as plain data (JSON), the same for equal specs; ``RunSpec(**d)`` makes it again.

        ``fmi_version`` appears only for FMI 3.0, so that an FMI 2.0 run keeps the identity it always had.
        """
        out = {"controller": self.controller, "scenario": self.scenario, "stop_time": self.stop_time,
               "step": self.step, "coupling": self.coupling, "tde_delay_steps": self.tde_delay_steps,
               "divergence_limit": self.divergence_limit, "overrides": dict(self.overrides)}
        if self.fmi_version != 2:
            out["fmi_version"] = self.fmi_version
        return out

    @property
    def run_id(self) -> str:
        """16 hex digits of the sha256 of :meth:`to_dict` as canonical JSON."""
        return run_id(self.to_dict())

    def replace(self, **changes: Any) -> RunSpec:
        """A new spec with ``changes`` (validated)."""
        fields = {**self.to_dict(), **changes}
        return RunSpec(**fields)

    @property
    def is_default(self) -> bool:
        """Whether every setting but the controller and the scenario is the default one."""
        return self.to_dict() == RunSpec(controller=self.controller, scenario=self.scenario).to_dict()

    # ------------------------------------------------------------------ derived
    def n_steps(self) -> int:
        """n = stop_time / h: the rows t_0 .. t_n."""
        return int(round(self.stop_time / self.step))

    def start_values(self) -> dict[str, dict[str, float | int]]:
        """Every parameter value each FMU is given, by component (``plant``, ``controller``, ``reference``, ``tde``).

        All values are set, not only those that differ from the FMUs' defaults, so that a run, an SSP
        archive and a container FMU reproduce the spec with FMUs whose defaults differ.
        """
        return {"plant": flat_dict(self.plant),
                "controller": {**flat_dict(self.controller_params), "sample_period": self.step},
                "reference": {"scenario": SCENARIO_CODES[self.scenario], **flat_dict(self.reference)},
                "tde": {"n_L": self.tde_delay_steps, "sample_period": self.step}}

    def parameters(self) -> dict[str, dict[str, Any]]:
        """Every parameter value of the run, by component, for the sidecar."""
        return {"plant": flat_dict(self.plant), "controller": flat_dict(self.controller_params),
                "reference": {"scenario": self.scenario, **flat_dict(self.reference)}}


def find_parameter(name: str, controller: str, scenario: str) -> FlatParam | None:
    """The parameter spec of ``name`` (``plant.m2``, ``controller.K_p[1]``, ``reference.period[1]``) in the run of
    ``controller`` on ``scenario``, or None if that run has no such parameter."""
    comp, _, var = name.partition(".")
    params = {"plant": PlantParams, "controller": get_controller(controller).default_params,
              "reference": SCENARIOS[scenario]}.get(comp)
    if params is None:
        return None
    return next((p for p in flatten(params()) if p.name == var), None)


def check_fmi_version(value: Any, name: str = "fmi") -> int:
    """``value`` if it is one of :data:`FMI_VERSIONS`, else ConfigError: ``fmi = 4 is not allowed: choose one of 2,
    3`` (``name`` names the setting)."""
    if isinstance(value, bool) or not isinstance(value, int) or value not in FMI_VERSIONS:
        raise ConfigError(f"{name} = {value!r} is not allowed: choose one of {', '.join(map(str, FMI_VERSIONS))}")
    return int(value)


def run_id(config: Mapping[str, Any]) -> str:
    """The id of a run: 16 hex digits of the sha256 of its :meth:`RunSpec.to_dict` (canonical JSON)."""
    return hashlib.sha256(json.dumps(dict(config), sort_keys=True).encode()).hexdigest()[:16]


def parse_set(items: list[str] | None) -> dict[str, str]:
    """``--set NAME=VALUE`` items as {name: text}; the RunSpec types and checks each value."""
    out: dict[str, str] = {}
    for item in items or []:
        name, sep, text = item.partition("=")
        name, text = name.strip(), text.strip()
        if not sep or not name or not text:
            raise ConfigError(f"--set {item!r} is not allowed: write NAME=VALUE, e.g. --set controller.K_p[1]=50")
        if name in out:
            raise ConfigError(f"--set {name} is not allowed twice: give each parameter once")
        out[name] = text
    return out


def _positive(name: str, v: Any) -> None:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
        raise ConfigError(f"{name} = {v!r} is not allowed: must be a finite number > 0")


def _check_name(component: str, name: str, params: Any, spec: RunSpec, entry: ControllerSpec) -> None:
    """Raise ConfigError for a parameter name ``params`` does not have: where it belongs, or the nearest name."""
    names = [p.name for p in flatten(params)]
    if name in names:
        return
    owner = {"plant": "the plant", "reference": f"the {spec.scenario} reference",
             "controller": f"controller {spec.controller}"}[component]
    where = ""
    if component == "reference":
        others = [s for s, ref in SCENARIOS.items() if s != spec.scenario and name in flat_dict(ref())]
        if others:
            where = f"; it belongs to the {others[0]} reference (--scenario {others[0]})"
    elif component == "controller":
        others = [c for c, entry in controllers().items() if name in flat_dict(entry.default_params())]
        if others:
            where = f"; it belongs to {', '.join(others)}"
    if not where:
        near = difflib.get_close_matches(name, names, n=1, cutoff=0.6)
        where = f"; did you mean {near[0]}?" if near else ""
    fmu = {"plant": "CablePlant", "reference": "Reference", "controller": entry.fmu}[component]
    raise ConfigError(f"{component} has no parameter named {name!r} ({owner}){where} "
                      f"(cable-cosim info fmus/{fmu}.fmu lists its {len(names)} parameters)")
