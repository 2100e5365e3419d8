"""Tuning files (TOML) of ``cable-cosim tune``: the schema and its validation.

A tuning file names the laws to tune, the search space of each, the objectives and the budget::

    controllers = ["pid_fontsm", "tde_smc"]     # registered controllers (master.registry)
    trials = 400                                # the budget: trials per controller (and per search)
    sampler = "nsga2"                           # "nsga2" (default), "tpe" or "random"
    seed = 1                                    # or seeds = [1, 2, 3]: one search per seed
    population_size = 50                        # NSGA-II's population (optional)

    [train]                                     # the runs that score a trial, as a study file's settings
    scenarios = ["sine"]                        # an objective is the mean over them ...
    over_scenarios = "mean"                     # ... or their "max"
    stop_time = 20.0                            # s
    step = 1e-3                                 # optional, as tde_delay_steps, coupling, divergence_limit
    fmi = 2                                     # the FMUs of every run: 2 (FMI 2.0) or 3 (FMI 3.0, fmu_dir/fmi3)
    [train.fixed]                               # applied to every run, as a study's [fixed]
    plant.tau_d_amplitude = 1.0

    [[objective]]                               # all minimised; default: these two
    metric = "rms_e_steady"                     # a per-joint metric of master.results.metrics
    joints = "sum"                              # "sum" or "max" over the two joints
    [[objective]]
    metric = "max_abs_tau"
    joints = "max"

    [[constraint]]                              # a trial that breaks one is infeasible
    metric = "max_abs_tau"
    joints = "max"
    max = 500.0

    [space.tde_smc]                             # --set names of the law's parameters
    "controller.K[1]" = { factor = [0.1, 10] }  # log-uniform over 0.1 .. 10 x the FMU's default
    "controller.M_bar[1]" = { log_uniform = [0.01, 1.0] }
    "controller.phi[1]" = { uniform = [0.01, 0.2] }

    [validate]                                  # the front's trials on what they were not tuned on
    scenarios = ["triangle"]
    stop_time = 20.0                            # default: [train]'s
    top = 10                                    # the most accurate Pareto trials of each law (default: all)
    [validate.monte_carlo]                      # a study file's [monte_carlo]
    samples = 20
    seed = 1
    plant.m2 = { uniform = [0.8, 1.2], relative = true }

    [[search]]                                  # more searches of every law, each its own Optuna study
    name = "budget"                             # with the file's settings unless it gives its own:
    sampler = "tpe"                             # sampler, seed(s), trials, population_size,
    objective = [{ metric = "rms_e_steady", joints = "sum" }]       # objective, constraint
    constraint = [{ metric = "max_abs_tau", joints = "max", max = [250.0, 350.0] }]   # one search per max

    [report.budgets]                            # the torque budgets of the report's table, per effort
    "max(max_abs_tau)" = [250.0, 350.0, 500.0]  # objective (default: the laws' Table 1 values)

An objective is named ``JOINTS(METRIC)`` (``sum(rms_e_steady)``); a trial's value is that of each
training run, then the mean (or max) over the scenarios. ``[[constraint]]`` entries at the top
level decide whether a trial is feasible (a trial that fails, diverges or has an objective that is
not defined is not); a search's own constraints only steer its sampler. Each search runs once per
seed, and once per ``max`` of a constraint that lists several.

Everything is checked before any run, with one-line errors naming the file, the section and the key
(:class:`TuneError`): the controllers, the metrics (defined for every listed law; a steady-phase
metric needs a stop time beyond 2 s), every bound of the space against its parameter's allowed
range (:mod:`fmu_support.paramspec`), and the training and validation runs (made as studies of
:mod:`master.studies.spec`).
"""
from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, NoReturn

from fmu_support.paramspec import ParameterError, check_value

from ..config import FMU_DIR, RunSpec, find_parameter
from ..errors import ConfigError
from ..registry import choices_hint, get_controller
from ..results.metrics import METRIC_COLUMNS, STEADY_FROM
from .spec import Study, flatten_keys, parse_study, read_toml
from .tune_spec import (
    TABLE1,
    Constraint,
    Objective,
    Search,
    SpaceParam,
    TuneError,
    TuneSpec,
    Validation,
    _fronts,
    _number,
    _validate_place,
)

TOP_KEYS = {"controllers", "trials", "sampler", "seed", "seeds", "population_size", "fmu_dir", "train", "objective",
            "constraint", "space", "validate", "search", "report"}
TRAIN_KEYS = {"scenarios", "stop_time", "step", "coupling", "tde_delay_steps", "divergence_limit", "fmi",
              "over_scenarios", "fixed"}
SEARCH_KEYS = {"name", "sampler", "seed", "seeds", "trials", "population_size", "objective", "constraint"}
VALIDATE_KEYS = {"scenarios", "stop_time", "top", "monte_carlo"}
SAMPLERS = ("nsga2", "tpe", "random")
JOINT_REDUCTIONS = ("sum", "max")
OVER_SCENARIOS = ("mean", "max")
SPACE_KINDS = ("log_uniform", "uniform", "factor")
DEFAULT_OBJECTIVES = (("rms_e_steady", "sum"), ("max_abs_tau", "max"))
#: metrics only some laws have, by the law output they come from (the others are defined for every law)
LAW_METRICS = {"k_hat_final": "k_hat", "k_hat_max": "k_hat", "tde_err_max": "H_hat", "tde_err_rms_steady": "H_hat",
               "singular_max": "singular_term", "singular_gt_10": "singular_term",
               "singular_gt_100": "singular_term"}

Fail = Callable[[str, str], NoReturn]


def load_tune(path: Path | str, fmu_dir: str | None = None, seed: int | None = None) -> TuneSpec:
    """Read and validate a tuning file (TuneError on the first problem); ``seed`` replaces every search's seeds."""
    path = Path(path)
    data, text = read_toml(path, "tuning file", TuneError)
    return parse_tune(data, path.name, text, fmu_dir, seed)


def parse_tune(data: dict[str, Any], name: str = "<tune>", text: str = "", fmu_dir: str | None = None,
               seed: int | None = None) -> TuneSpec:
    """Validate a tuning file given as the dictionary of its TOML."""
    def fail(where: str, msg: str) -> NoReturn:
        raise TuneError(f"tuning file {name}: {where}{': ' if where else ''}{msg}")

    for key in data:
        if key not in TOP_KEYS:
            fail(key, f"unknown key (allowed: {', '.join(sorted(TOP_KEYS))})")
    train_raw = _table(data, "train", fail, required=True)
    for key in train_raw:
        if key not in TRAIN_KEYS:
            fail(f"[train] {key}", f"unknown key (allowed: {', '.join(sorted(TRAIN_KEYS))})")
    for key in ("scenarios", "stop_time"):
        if key not in train_raw:
            fail(f"[train] {key}", "is missing")
    study_data = {k: v for k, v in train_raw.items() if k != "over_scenarios"}
    study_data["controllers"] = data.get("controllers")
    train = parse_study(study_data, name, label="tuning file", place=_train_place)
    controllers = train.controllers
    over = train_raw.get("over_scenarios", "mean")
    if over not in OVER_SCENARIOS:
        fail("[train] over_scenarios", f"{over!r} is not allowed: choose one of {', '.join(OVER_SCENARIOS)}")
    fmu_dir = fmu_dir or data.get("fmu_dir", FMU_DIR)
    if not isinstance(fmu_dir, str):
        fail("fmu_dir", f"{fmu_dir!r} is not allowed: must be a folder name")

    validation = _validation(data, train, name, fail)
    stop_times = [("[train] stop_time", train.stop_time)]
    if validation is not None:
        stop_times.append(("[validate] stop_time", validation.stop_time))

    def objectives_of(entries: Any, where: str) -> tuple[Objective, ...]:
        if not isinstance(entries, list) or not entries or not all(isinstance(e, dict) for e in entries):
            fail(where, f"{entries!r} is not allowed: give [[objective]] tables of metric and joints")
        out = tuple(_objective(e, f"{where}[{k}]", controllers, stop_times, fail, ("metric", "joints"))
                    for k, e in enumerate(entries))
        if len({o.label for o in out}) != len(out):
            fail(where, "an objective is listed twice")
        return out

    def constraints_of(entries: Any, where: str, several: bool) -> list[list[Constraint]]:
        """Each entry's constraints: one, or one per listed max when ``several``."""
        if not isinstance(entries, list) or not all(isinstance(e, dict) for e in entries):
            fail(where, f"{entries!r} is not allowed: give [[constraint]] tables of metric, joints and max")
        out = []
        for k, e in enumerate(entries):
            at = f"{where}[{k}]"
            o = _objective(e, at, controllers, stop_times, fail, ("metric", "joints", "max"))
            maxima = e.get("max")
            if several and isinstance(maxima, list) and maxima:
                values = maxima
            else:
                values = [maxima]
            for m in values:
                if isinstance(m, bool) or not isinstance(m, (int, float)) or not math.isfinite(m):
                    fail(f"{at} max", f"{m!r} is not allowed: must be a finite number"
                                      + (" or a list of them" if several else ""))
            out.append([Constraint(o, float(m)) for m in values])
        return out

    objectives = objectives_of(data.get("objective", [{"metric": m, "joints": j} for m, j in DEFAULT_OBJECTIVES]),
                               "[[objective]]")
    constraints = tuple(c for group in constraints_of(data.get("constraint", []), "[[constraint]]", False)
                        for c in group)
    spaces = _spaces(data, controllers, train, validation, fail)

    trials = _integer(data.get("trials"), "trials", 1, fail)
    top = _search_settings(data, "", fail, seed, trials=trials, sampler="nsga2", seeds=[0], population_size=50)
    searches = _expand_search(top["sampler"], top, objectives, constraints, [])
    names = {top["sampler"]}
    raw_searches = data.get("search", [])
    if not isinstance(raw_searches, list) or not all(isinstance(s, dict) for s in raw_searches):
        fail("[[search]]", "must be an array of tables ([[search]] entries)")
    for k, raw in enumerate(raw_searches):
        where = f"[[search]][{k}]"
        for key in raw:
            if key not in SEARCH_KEYS:
                fail(f"{where} {key}", f"unknown key (allowed: {', '.join(sorted(SEARCH_KEYS))})")
        label = raw.get("name")
        if not isinstance(label, str) or not label or "/" in label or label == TABLE1:
            fail(f"{where} name", f"{label!r} is not allowed: give each search a name without '/' (not {TABLE1})")
        if label in names:
            fail(f"{where} name", f"{label!r} is not allowed: another search has that name (the file's own search "
                                  f"is named after its sampler, {top['sampler']})")
        names.add(label)
        settings = _search_settings(raw, f"{where} ", fail, seed, **top)
        own_objectives = objectives_of(raw["objective"], f"{where} objective") if "objective" in raw else objectives
        own = constraints_of(raw.get("constraint", []), f"{where} constraint", True)
        searches += _expand_search(label, settings, own_objectives, constraints, own)

    budgets = _budgets(data, _fronts(objectives, searches), fail)
    return TuneSpec(name, text, controllers, train, over, objectives, constraints, spaces, searches, validation,
                    budgets, fmu_dir)


# ------------------------------------------------------------------ sections
def _train_place(where: str) -> str:
    """Where a [train] setting's error is, from the place the study parser names."""
    if where.startswith("[fixed]"):
        return "[train.fixed]" + where[len("[fixed]"):]
    if where == "controllers" or where.startswith("["):
        return where
    return f"[train] {where}" if where else "[train]"


def _table(data: Mapping[str, Any], key: str, fail: Fail, required: bool = False) -> dict[str, Any]:
    if key not in data:
        if required:
            fail(f"[{key}]", "is missing")
        return {}
    value = data[key]
    if not isinstance(value, dict):
        fail(f"[{key}]", "must be a table")
    return value


def _integer(v: Any, where: str, least: int, fail: Fail) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or v < least:
        fail(where, f"{v!r} is not allowed: must be an integer >= {least}")
    return v


def _objective(entry: Mapping[str, Any], where: str, controllers: list[str], stop_times: list[tuple[str, float]],
               fail: Fail, keys: tuple[str, ...]) -> Objective:
    for key in entry:
        if key not in keys:
            fail(f"{where} {key}", f"unknown key (allowed: {', '.join(keys)})")
    metric, joints = entry.get("metric"), entry.get("joints", "sum")
    if metric not in METRIC_COLUMNS:
        fail(f"{where} metric", f"{metric!r} is not allowed: {choices_hint(str(metric), METRIC_COLUMNS)}")
    if joints not in JOINT_REDUCTIONS:
        fail(f"{where} joints", f"{joints!r} is not allowed: choose one of {', '.join(JOINT_REDUCTIONS)}")
    output = LAW_METRICS.get(metric)
    if output is not None:
        lacking = [c for c in controllers if all(base != output for base, _, _ in get_controller(c).law.OUTPUTS)]
        if lacking:
            fail(f"{where} metric", f"{metric!r} is not allowed: it is not defined for {', '.join(lacking)} "
                                    f"(a law without a {output} output)")
    if "steady" in metric:
        for at, t in stop_times:
            if t <= STEADY_FROM:
                fail(f"{where} metric", f"{metric!r} is not allowed: a steady-phase metric (t > {STEADY_FROM:g} s) "
                                        f"needs {at} > {STEADY_FROM:g} s (it is {t:g} s)")
    return Objective(metric, joints)


def _validation(data: Mapping[str, Any], train: Study, name: str, fail: Fail) -> Validation | None:
    raw = _table(data, "validate", fail)
    if not raw:
        return None
    for key in raw:
        if key not in VALIDATE_KEYS:
            fail(f"[validate] {key}", f"unknown key (allowed: {', '.join(sorted(VALIDATE_KEYS))})")
    if "scenarios" not in raw:
        fail("[validate] scenarios", "is missing")
    stop_time = raw.get("stop_time", train.stop_time)
    top = raw.get("top")
    if top is not None:
        _integer(top, "[validate] top", 1, fail)
    mc = raw.get("monte_carlo")
    if mc is not None and not isinstance(mc, dict):
        fail("[validate.monte_carlo]", "must be a table")
    data_ = {"controllers": train.controllers, "scenarios": raw["scenarios"], "stop_time": stop_time,
             "step": train.step, "coupling": train.coupling, "tde_delay_steps": train.tde_delay_steps,
             "divergence_limit": train.divergence_limit, "fmi": train.fmi_version, "fixed": train.fixed}
    if mc is not None:
        data_["monte_carlo"] = mc
    study = parse_study(data_, name, label="tuning file", place=_validate_place)  # every validation run is valid
    return Validation(tuple(study.scenarios), study.stop_time, top, mc)


def _spaces(data: Mapping[str, Any], controllers: list[str], train: Study, validation: Validation | None,
            fail: Fail) -> dict[str, tuple[SpaceParam, ...]]:
    raw = _table(data, "space", fail, required=True)
    for c in raw:
        if c not in controllers:
            fail(f"[space.{c}]", f"is not allowed: {c!r} is not in controllers ({', '.join(controllers)})")
    mc_names: set[str] = set()
    if validation is not None and validation.monte_carlo is not None:
        mc_names = set(flatten_keys(dict(validation.monte_carlo), is_leaf=lambda v: not isinstance(v, dict) or any(
            k in v for k in ("uniform", "normal", "lognormal"))))
    spaces: dict[str, tuple[SpaceParam, ...]] = {}
    for c in controllers:
        if c not in raw:
            fail(f"[space.{c}]", f"is missing: give the parameters to tune of every listed controller ({c})")
        table = raw[c]
        if not isinstance(table, dict) or not table:
            fail(f"[space.{c}]", "must be a table of at least one parameter")
        params = flatten_keys(table, is_leaf=lambda v: not isinstance(v, dict) or any(k in v for k in SPACE_KINDS))
        out = []
        for key, spec in params.items():
            where = f"[space.{c}] {key}"
            if key in train.fixed:
                fail(where, "is also in [train.fixed]")
            if key in mc_names:
                fail(where, "is also in [validate.monte_carlo]")
            out.append(_space_param(key, spec, c, train.scenarios[0], where, fail))
        spaces[c] = tuple(out)
    return spaces


def _space_param(key: str, spec: Any, controller: str, scenario: str, where: str, fail: Fail) -> SpaceParam:
    comp, _, var = key.partition(".")
    if comp != "controller" or not var:
        fail(where, "the name must be controller.VARIABLE: a search space holds the law's own parameters")
    p = find_parameter(key, controller, scenario)
    if p is None:  # the run spec's error names the nearest parameter, or the law it belongs to
        try:
            RunSpec(controller=controller, scenario=scenario, overrides={key: 0.0})
        except ConfigError as exc:
            fail(where, str(exc))
        fail(where, f"controller {controller} has no parameter named {var!r}")
    kinds = [k for k in SPACE_KINDS if isinstance(spec, dict) and k in spec]
    if not isinstance(spec, dict) or len(kinds) != 1 or len(spec) != 1:
        fail(where, f"{spec!r} is not allowed: write {{ log_uniform = [lo, hi] }}, {{ uniform = [lo, hi] }} or "
                    "{ factor = [a, b] } (log-uniform over a..b times the default)")
    kind = kinds[0]
    pair = spec[kind]
    label = f"{kind} = {pair!r}"
    if not isinstance(pair, list) or len(pair) != 2 or not all(_number(x) for x in pair):
        fail(where, f"{label} is not allowed: must be two finite numbers")
    a, b = float(pair[0]), float(pair[1])
    if not a < b:
        fail(where, f"{label} is not allowed: the first number must be < the second")
    if kind in ("log_uniform", "factor") and a <= 0:
        fail(where, f"{label} is not allowed: a log-uniform range needs numbers > 0")
    if p.is_integer:
        if kind == "factor" or not (a.is_integer() and b.is_integer()):
            fail(where, f"{label} is not allowed: {var} is an integer parameter: give uniform or log_uniform = "
                        "[lo, hi] of integers")
    if kind == "factor":
        default = float(p.value)
        if default == 0:
            fail(where, f"{label} is not allowed: the default of {var} is 0, so a factor range is empty: give "
                        "uniform or log_uniform bounds")
        if default < 0:
            fail(where, f"{label} is not allowed: the default of {var} is negative ({default!r}), and a log-uniform "
                        "range needs numbers > 0: give uniform bounds")
        low, high = a * default, b * default
    else:
        low, high = a, b
    for bound, v in (("lower", low), ("upper", high)):
        try:
            check_value("controller", var, int(v) if p.is_integer else v, p.check)
        except ParameterError as exc:
            fail(where, f"{label} is not allowed: its {bound} bound {v!r} is outside the parameter's range "
                        f"({exc})")
    return SpaceParam(key, kind, a, b, low, high, kind != "uniform", p.is_integer)


def _search_settings(raw: Mapping[str, Any], where: str, fail: Fail, seed: int | None, *, trials: int, sampler: str,
                     seeds: list[int], population_size: int) -> dict[str, Any]:
    """The sampler, seeds, trials and population of the file (``where`` = "") or of a [[search]]."""
    sampler = raw.get("sampler", sampler)
    if sampler not in SAMPLERS:
        fail(f"{where}sampler", f"{sampler!r} is not allowed: {choices_hint(str(sampler), SAMPLERS)}")
    if "seed" in raw and "seeds" in raw:
        fail(f"{where}seeds", "give seed or seeds, not both")
    if "seed" in raw:
        seeds = [raw["seed"]]
    elif "seeds" in raw:
        seeds = raw["seeds"]
        if not isinstance(seeds, list) or not seeds:
            fail(f"{where}seeds", f"{seeds!r} is not allowed: must be a non-empty list of integers >= 0")
    for s in seeds:
        _integer(s, f"{where}{'seeds' if 'seeds' in raw else 'seed'}", 0, fail)
    if len(set(seeds)) != len(seeds):
        fail(f"{where}seeds", f"{seeds!r} is not allowed: a seed is listed twice")
    if seed is not None:
        seeds = [seed]
    if "trials" in raw:
        trials = _integer(raw["trials"], f"{where}trials", 1, fail)
    population_size = _integer(raw.get("population_size", population_size), f"{where}population_size", 2, fail)
    if "population_size" in raw and sampler != "nsga2":
        fail(f"{where}population_size", f"is not allowed: only the nsga2 sampler has a population ({sampler})")
    return {"trials": trials, "sampler": sampler, "seeds": list(seeds), "population_size": population_size}


def _expand_search(name: str, settings: Mapping[str, Any], objectives: tuple[Objective, ...],
                   constraints: tuple[Constraint, ...], own: list[list[Constraint]]) -> list[Search]:
    """One Search per seed and per combination of the maxima of the search's own constraints."""
    out = []
    for seed in settings["seeds"]:
        for combo in itertools.product(*own) if own else [()]:
            expanded = "".join(f"/{c.label}" for c, group in zip(combo, own) if len(group) > 1)
            every = tuple({c.label: c for c in constraints + tuple(combo)}.values())  # each constraint once
            out.append(Search(f"{name}/seed={seed}{expanded}", name, settings["sampler"], seed, settings["trials"],
                              settings["population_size"], objectives, every))
    return out


def _budgets(data: Mapping[str, Any], fronts: list[tuple[Objective, ...]], fail: Fail) -> dict[str, list[float]]:
    report = _table(data, "report", fail)
    for key in report:
        if key != "budgets":
            fail(f"[report] {key}", "unknown key (allowed: budgets)")
    raw = report.get("budgets", {})
    if not isinstance(raw, dict):
        fail("[report.budgets]", "must be a table of effort objective = [budgets]")
    efforts = [f[1].label for f in fronts if len(f) >= 2]
    out: dict[str, list[float]] = {}
    for label, values in raw.items():
        where = f"[report.budgets] {label}"
        if label not in efforts:
            fail(where, f"is not allowed: budgets are given for the second objective of a front "
                        f"({', '.join(efforts) or 'none: no search has two objectives'})")
        if not isinstance(values, list) or not values or not all(_number(v) and v > 0 for v in values):
            fail(where, f"{values!r} is not allowed: must be a non-empty list of numbers > 0")
        out[label] = sorted(float(v) for v in values)
    return out
