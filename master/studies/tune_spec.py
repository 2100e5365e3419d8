"""A validated tuning file: :class:`TuneSpec` and its parts, and the objectives of a trial.

:func:`master.studies.tune_file.load_tune` reads a tuning file into a TuneSpec. An objective is named
``JOINTS(METRIC)`` (``sum(rms_e_steady)``, ``max(max_abs_tau)``): a per-joint metric of
:mod:`master.results.metrics` reduced over the two joints by sum or max, for one run; a trial's value
is the mean (or the max, ``over_scenarios = "max"``) over its training runs, one per ``[train]`` scenario.
"""
from __future__ import annotations

import dataclasses
import math
import numbers
from collections.abc import Mapping, Sequence
from typing import Any

from ..errors import ConfigError
from ..results.metrics import JOINTS, METRIC_NAMES
from ..results.units import metric_unit, table_units
from .engine import PlannedRun
from .spec import Study, parse_study

TABLE1 = "table1"  # the search label of each law's Table 1 point in trials.csv
UNCOUNTED = ("refused", "interrupted")  # the statuses of trials that were not run and do not count


class TuneError(ConfigError):
    """A tuning file value that is not allowed; the message names the file, section and key."""


@dataclasses.dataclass(frozen=True)
class Objective:
    """``JOINTS(METRIC)``: a per-joint metric reduced over the joints by sum or max; minimised."""

    metric: str
    joints: str

    @property
    def label(self) -> str:
        return f"{self.joints}({self.metric})"

    def of_run(self, metrics: Mapping[str, Any]) -> float | None:
        """The value for one run's metrics (``metric[joint]``); None if a joint's metric is not defined."""
        values = [metrics.get(f"{self.metric}[{i}]") for i in JOINTS]
        if any(not _number(v) for v in values):
            return None
        x = [float(v) for v in values if v is not None]
        return x[0] + x[1] if self.joints == "sum" else max(x)


@dataclasses.dataclass(frozen=True)
class Constraint:
    """``JOINTS(METRIC) <= max``."""

    objective: Objective
    max: float

    @property
    def label(self) -> str:
        return f"{self.objective.label}<={self.max:g}"


@dataclasses.dataclass(frozen=True)
class SpaceParam:
    """One parameter of a law's search space: sampled over [low, high], log-uniformly if ``log``."""

    name: str  # the --set name, controller.VARIABLE
    kind: str  # log_uniform, uniform or factor, as written
    a: float
    b: float
    low: float
    high: float
    log: bool
    integer: bool

    def distribution(self) -> Any:
        """The Optuna distribution the sampler draws the parameter from."""
        from optuna.distributions import FloatDistribution, IntDistribution

        if self.integer:
            return IntDistribution(int(self.low), int(self.high), log=self.log)
        return FloatDistribution(self.low, self.high, log=self.log)


@dataclasses.dataclass(frozen=True)
class Search:
    """One Optuna study per listed law: a sampler and its seed, the budget, objectives and constraints."""

    label: str  # NAME/seed=N, with /CONSTRAINT for each expanded constraint
    name: str
    sampler: str
    seed: int
    trials: int
    population_size: int
    objectives: tuple[Objective, ...]
    constraints: tuple[Constraint, ...]  # the file's, then the search's own

    def to_dict(self) -> dict[str, Any]:
        return {"label": self.label, "name": self.name, "sampler": self.sampler, "seed": self.seed,
                "trials": self.trials, "population_size": self.population_size,
                "objectives": [o.label for o in self.objectives],
                "constraints": [c.label for c in self.constraints]}


@dataclasses.dataclass(frozen=True)
class Validation:
    """``[validate]``: the validation scenarios and stop time, how many Pareto trials, the Monte Carlo plants."""

    scenarios: tuple[str, ...]
    stop_time: float
    top: int | None
    monte_carlo: Mapping[str, Any] | None  # the study file's [monte_carlo] table, as written


@dataclasses.dataclass
class TuneSpec:
    """A validated tuning file."""

    path: str
    text: str
    controllers: list[str]
    train: Study  # the training runs at Table 1's gains: controllers x [train] scenarios
    over_scenarios: str
    objectives: tuple[Objective, ...]  # the file's [[objective]]: the report's main front
    constraints: tuple[Constraint, ...]  # the file's [[constraint]]: feasibility
    spaces: dict[str, tuple[SpaceParam, ...]]
    searches: list[Search]
    validation: Validation | None
    budgets: dict[str, list[float]]  # effort objective label -> the report's budgets (empty: Table 1's)
    fmu_dir: str
    _validation_runs: dict[tuple, list[tuple[str, PlannedRun]]] = dataclasses.field(
        default_factory=dict, repr=False, compare=False)

    @property
    def parameters(self) -> list[str]:
        """Every space parameter's --set name, in file order (a trials.csv column each)."""
        return list(dict.fromkeys(p.name for space in self.spaces.values() for p in space))

    @property
    def measured(self) -> list[Objective]:
        """Every objective and constrained quantity of the file and its searches, once each, in file order."""
        found: dict[str, Objective] = {}
        for objectives in [self.objectives, *(s.objectives for s in self.searches)]:
            for o in objectives:
                found.setdefault(o.label, o)
        for constraints in [self.constraints, *(s.constraints for s in self.searches)]:
            for c in constraints:
                found.setdefault(c.objective.label, c.objective)
        return list(found.values())

    def fronts(self) -> list[tuple[Objective, ...]]:
        """The objective sets whose Pareto fronts the report gives: the file's [[objective]], then every other set of
        two or more objectives of its searches."""
        return _fronts(self.objectives, self.searches)

    def table1_runs(self, controller: str) -> list[PlannedRun]:
        """The training runs of ``controller`` at Table 1's gains (and [train.fixed]), one per scenario."""
        by_scenario = {p.spec.scenario: p for p in self.train.runs() if p.spec.controller == controller}
        return [by_scenario[s] for s in self.train.scenarios]

    def trial_runs(self, controller: str, params: Mapping[str, float | int]) -> list[PlannedRun]:
        """The training runs of a trial; ConfigError if the law refuses the parameters (e.g. k_1_min >= k_1_max)."""
        return [dataclasses.replace(p, spec=p.spec.replace(overrides={**self.train.fixed, **params}))
                for p in self.table1_runs(controller)]

    def trial_values(self, rows: Sequence[Mapping[str, Any]]) -> dict[str, float | None]:
        """Every objective label's value for a trial whose training runs gave ``rows`` (scenario order)."""
        out: dict[str, float | None] = {}
        for o in self.measured:
            values = [o.of_run(r) for r in rows]
            if any(v is None for v in values):
                out[o.label] = None
            else:
                x = [float(v) for v in values if v is not None]
                out[o.label] = sum(x) / len(x) if self.over_scenarios == "mean" else max(x)
        return out

    def feasible(self, status: str, values: Mapping[str, float | None]) -> bool:
        """Whether a trial counts for the fronts: it ran ok, the file's objectives are defined, its constraints hold."""
        if status != "ok":
            return False
        needed = [o.label for o in self.objectives] + [c.objective.label for c in self.constraints]
        if any(not _number(values.get(label)) for label in needed):
            return False
        return all(_at_most(values[c.objective.label], c.max) for c in self.constraints)

    def validation_runs(self, controller: str, params: Mapping[str, float | int]) -> list[tuple[str, PlannedRun]]:
        """``(plant, run)`` of a trial's validation: each validation scenario on the nominal plant (``"nominal"``)
        and on every Monte Carlo plant (``"mc"``); made once per trial's parameters."""
        if self.validation is None:
            return []
        key = (controller, tuple(sorted(params.items())))
        if key in self._validation_runs:
            return self._validation_runs[key]
        out: list[tuple[str, PlannedRun]] = []
        for plant, mc in (("nominal", None), ("mc", self.validation.monte_carlo)):
            if plant == "mc" and mc is None:
                continue
            study = parse_study(self._validation_data(controller, {**self.train.fixed, **params}, mc), self.path,
                                label="tuning file", place=_validate_place)
            out += [(plant, p) for p in study.runs()]
        self._validation_runs[key] = out
        return out

    def validation_varied(self) -> list[str]:
        """The names the Monte Carlo plants of [validate.monte_carlo] vary (validation.csv columns)."""
        if self.validation is None or self.validation.monte_carlo is None:
            return []
        study = parse_study(self._validation_data(self.controllers[0], self.train.fixed,
                                                  self.validation.monte_carlo), self.path, label="tuning file",
                            place=_validate_place)
        return study.varied

    def _validation_data(self, controller: str, fixed: Mapping[str, Any],
                         mc: Mapping[str, Any] | None) -> dict[str, Any]:
        assert self.validation is not None
        t = self.train
        data: dict[str, Any] = {"controllers": [controller], "scenarios": list(self.validation.scenarios),
                                "stop_time": self.validation.stop_time, "step": t.step, "coupling": t.coupling,
                                "tde_delay_steps": t.tde_delay_steps, "divergence_limit": t.divergence_limit,
                                "fmi": t.fmi_version, "fixed": dict(fixed)}
        if mc is not None:
            data["monte_carlo"] = dict(mc)
        return data

    def identity(self) -> dict[str, Any]:
        """What a resumed tune must share with the one it continues (everything but budgets, validation, report).

        ``fmi_version`` appears only for FMI 3.0 (as in :meth:`master.config.RunSpec.to_dict`), so that an FMI 2.0
        tune keeps the identity it always had.
        """
        t = self.train
        out = {"controllers": self.controllers, "scenarios": t.scenarios, "stop_time": t.stop_time, "step": t.step,
               "coupling": t.coupling, "tde_delay_steps": t.tde_delay_steps, "divergence_limit": t.divergence_limit,
               "fixed": t.fixed, "over_scenarios": self.over_scenarios,
               "objectives": [o.label for o in self.objectives], "constraints": [c.label for c in self.constraints],
               "spaces": {c: [[p.name, p.kind, p.a, p.b] for p in space] for c, space in self.spaces.items()},
               "searches": [{k: v for k, v in s.to_dict().items() if k != "trials"} for s in self.searches]}
        if t.fmi_version != 2:
            out["fmi_version"] = t.fmi_version
        return out


def _validate_place(where: str) -> str:
    if where.startswith("[monte_carlo]"):
        return "[validate.monte_carlo]" + where[len("[monte_carlo]"):]
    if where.startswith("[fixed]"):
        return "[train.fixed]" + where[len("[fixed]"):]
    return f"[validate] {where}" if where else "[validate]"


def _number(v: Any) -> bool:
    """Whether ``v`` is a finite number (not None, NaN, inf or a bool)."""
    return isinstance(v, numbers.Real) and not isinstance(v, bool) and math.isfinite(v)


def _at_most(v: float | None, bound: float) -> bool:
    return v is not None and v <= bound


def _fronts(objectives: tuple[Objective, ...], searches: list[Search]) -> list[tuple[Objective, ...]]:
    """The file's objectives, then every other objective set of two or more objectives of its searches."""
    sets: dict[tuple[str, ...], tuple[Objective, ...]] = {tuple(o.label for o in objectives): objectives}
    for objs in (s.objectives for s in searches):
        if len(objs) >= 2:
            sets.setdefault(tuple(o.label for o in objs), objs)
    return list(sets.values())


def trial_columns(tune: TuneSpec) -> list[str]:
    """The columns of ``trials.csv`` (and ``pareto.csv``)."""
    return ["controller", "search", "trial", *tune.parameters, "status", "message", "feasible",
            *(o.label for o in tune.measured), *(f"{s}:{m}" for s in tune.train.scenarios for m in METRIC_NAMES),
            "wall_s"]


def validation_columns(tune: TuneSpec) -> list[str]:
    """The columns of ``validation.csv``: one validation run of a trial per line."""
    return ["run_id", "controller", "search", "trial", "scenario", "plant", "sample", *tune.validation_varied(),
            "status", "message", *(o.label for o in tune.measured), *METRIC_NAMES, "wall_s"]


def _measured_units(tune: TuneSpec) -> dict[str, str | None]:
    """The units of a tune's own columns: an objective or constrained quantity has its metric's unit (a sum or
    maximum over the joints keeps it); ``search``, ``trial`` and ``feasible`` are not quantities."""
    return {"search": None, "trial": None, "feasible": None,
            **{o.label: metric_unit(o.metric, tune.controllers) for o in tune.measured}}


def trial_units(tune: TuneSpec) -> dict[str, str | None]:
    """The unit of each column of ``trials.csv`` (and ``pareto.csv``), in order (``trials.units.json``)."""
    per_run = {f"{s}:{m}": metric_unit(m, tune.controllers) for s in tune.train.scenarios for m in METRIC_NAMES}
    return table_units(trial_columns(tune), tune.controllers, tune.train.scenarios,
                       {**_measured_units(tune), **per_run})


def validation_units(tune: TuneSpec) -> dict[str, str | None]:
    """The unit of each column of ``validation.csv``, in order (``validation.units.json``)."""
    scenarios = tune.validation.scenarios if tune.validation is not None else tune.train.scenarios
    return table_units(validation_columns(tune), tune.controllers, scenarios,
                       {**_measured_units(tune), "plant": None, "sample": None})
