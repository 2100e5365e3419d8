"""Study files (TOML): the schema, its validation and the expansion into runs.

A study file names the runs of a parameter study::

    controllers = ["pid_fontsm", "tde_smc"]     # registered controllers (master.registry)
    scenarios = ["sine", "triangle"]
    stop_time = 20.0                            # s
    step = 1e-3                                 # s
    coupling = "gauss-seidel"
    tde_delay_steps = 1                         # L = n h
    fmi = 2                                     # the FMUs: FMI 2.0 (fmu_dir) or 3 (FMI 3.0, fmu_dir/fmi3)
    divergence_limit = 100.0                    # rad (optional)
    save_series = false                         # per-run CSV + JSON, as `cable-cosim run` writes
    output_interval = 0.01                      # s, with save_series: the rows at t = k DT (optional)
    variables = ["plant.q", "controller.*"]     # with save_series: the columns kept (optional)
    format = "parquet"                          # with save_series: csv (default) or parquet

    [grid]                                      # full factorial over every entry
    "controller.K_p[1]" = [20.0, 40.0]
    tde_delay_steps = [1, 2, 5]

    [monte_carlo]
    samples = 200
    seed = 1
    sampling = "random"                         # or "sobol" (SALib's Saltelli scheme)
    plant.m2 = { uniform = [0.8, 1.2], relative = true }   # factor on the FMU's default
    "plant.F_c[1]" = { normal = [5.0, 0.5] }                # absolute
    "plant.k_p[1]" = { lognormal = [9.9, 0.1] }             # mu, sigma of ln(value)

    [fixed]                                     # applied to every run
    plant.tau_d_amplitude = 2.0

Names are the FMI names of ``--set`` (``plant.*``, ``controller.*``, ``reference.*``) and
``tde_delay_steps``. The runs are controllers x scenarios x grid points x samples; the same
draws (common random numbers) serve every controller, scenario and grid point, and raising
``samples`` keeps the earlier draws (so ``--resume`` reuses their runs). Every run's
configuration is validated (a :class:`master.config.RunSpec` is made) before anything is submitted;
``fmi`` (``cable-cosim study --fmi`` overrides it) is every run's ``RunSpec.fmi_version``, so
the runs of ``fmi = 3`` have other run ids than the same study's FMI 2.0 runs;
an error is one line naming the file, the section and the key (:class:`StudyError`). A
``controller.*`` name whose unit differs between the listed controllers (``K_p[1]`` is unitless in
the proposed law and N.m/rad in the PIDs) is refused: list such controllers in separate studies.
"""
from __future__ import annotations

import dataclasses
import itertools
import math
import re
import sys
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any, NoReturn

import numpy as np

from signal_fmu.reference import SCENARIOS

from ..config import COUPLINGS, FMU_DIR, RunSpec, check_fmi_version, find_parameter
from ..errors import ConfigError
from ..registry import controllers as registered_controllers
from ..results.selection import OutputSelection
from .engine import PlannedRun

if sys.version_info >= (3, 11):
    import tomllib
else:  # Python 3.10
    import tomli as tomllib

OUTPUT_KEYS = ("output_interval", "variables", "format")  # the data files of save_series (OutputSelection)
TOP_KEYS = {"controllers", "scenarios", "stop_time", "step", "coupling", "tde_delay_steps", "divergence_limit",
            "fmi", "save_series", "fmu_dir", "grid", "monte_carlo", "fixed", *OUTPUT_KEYS}
DISTRIBUTIONS = ("uniform", "normal", "lognormal")
MC_KEYS = {"samples", "seed", "sampling"}
DELAY = "tde_delay_steps"


class StudyError(ConfigError):
    """A study file value that is not allowed; the message names the file, section and key."""


@dataclasses.dataclass(frozen=True)
class Distribution:
    """One Monte Carlo parameter: uniform [lo, hi], normal [mean, sd] or lognormal [mu, sigma] of ln(x)."""

    name: str  # component.variable or tde_delay_steps
    kind: str
    a: float
    b: float
    relative: bool  # the draw is a factor on the parameter's default

    def from_unit(self, u: np.ndarray) -> np.ndarray:
        """Map uniform numbers u in (0, 1) to draws of this distribution (inverse CDF)."""
        from statistics import NormalDist
        if self.kind == "uniform":
            if self.name == DELAY:  # integers lo..hi, each equally likely
                return np.floor(self.a + u * (self.b - self.a + 1)).clip(self.a, self.b)
            return self.a + u * (self.b - self.a)
        z = np.array([NormalDist().inv_cdf(float(x)) for x in u])
        return self.a + self.b * z if self.kind == "normal" else np.exp(self.a + self.b * z)


@dataclasses.dataclass
class Study:
    """A validated study: its settings and the expanded list of runs (:meth:`runs`)."""

    path: str
    text: str  # the file as read
    controllers: list[str]
    scenarios: list[str]
    stop_time: float
    step: float
    coupling: str
    tde_delay_steps: int
    divergence_limit: float
    save_series: bool
    fmu_dir: str
    grid: dict[str, list[Any]]
    distributions: list[Distribution]
    samples: int
    seed: int
    sampling: str  # "none" (no [monte_carlo]), "random" or "sobol"
    fixed: dict[str, float | int]
    draws: np.ndarray  # (n_samples, n_distributions) factors or values, before `relative` is applied
    planned: list[PlannedRun] = dataclasses.field(default_factory=list)
    # (controller, scenario, grid point) -> the run_id of each sample, in design order (runs may repeat)
    sample_ids: dict[tuple, list[str]] = dataclasses.field(default_factory=dict)
    output: OutputSelection = dataclasses.field(default_factory=OutputSelection)  # what save_series files keep
    fmi_version: int = 2  # the FMI version of the FMUs every run uses (RunSpec.fmi_version)

    @property
    def varied(self) -> list[str]:
        """The names that vary between runs, grid first, in file order."""
        return list(self.grid) + [d.name for d in self.distributions if d.name not in self.grid]

    def runs(self) -> list[PlannedRun]:
        """Every distinct run of the study, in design order."""
        return self.planned

    def with_fmi_version(self, fmi_version: int) -> Study:
        """The same study with the FMUs of FMI ``fmi_version`` (checked by the caller): its runs made again."""
        if fmi_version == self.fmi_version:
            return self
        study = dataclasses.replace(self, fmi_version=fmi_version, planned=[], sample_ids={})

        def fail(where: str, msg: str) -> NoReturn:
            raise StudyError(f"study {self.path}: {where}{': ' if where else ''}{msg}")

        study.planned = _expand(study, fail)
        return study


def read_toml(path: Path, kind: str, error: type[ConfigError]) -> tuple[dict[str, Any], str]:
    """The table and the text of the TOML file ``path``; ``error`` (one line naming the ``kind`` of file, e.g.
    "study file") if it cannot be read or is no valid TOML, with the hint to quote a dotted key."""
    try:
        text = path.read_text()
    except OSError as exc:
        raise error(f"{kind} {path}: cannot be read ({exc.strerror})") from None
    try:
        return tomllib.loads(text), text
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{kind} {path.name}: not valid TOML: {exc}{_toml_hint(str(exc), text)}") from None


def load_study(path: Path | str, fmu_dir: str | None = None, fmi_version: int | None = None) -> Study:
    """Read, validate and expand a study file (StudyError on the first problem); ``fmu_dir`` and ``fmi_version``
    replace the file's ``fmu_dir`` and ``fmi``."""
    path = Path(path)
    data, text = read_toml(path, "study file", StudyError)
    return parse_study(data, path.name, text, fmu_dir, fmi_version=fmi_version)


def _toml_hint(message: str, text: str) -> str:
    """A hint for the TOML error ``message`` of ``text``: a key with an index (``controller.K_p[1] = 50``) must be
    quoted (``"controller.K_p[1]" = 50``), for TOML reads ``[`` as the start of a table's name."""
    where = re.search(r"at line (\d+)", message)
    lines = text.splitlines()
    if where is None or not 1 <= int(where.group(1)) <= len(lines):
        return ""
    key = re.match(r"\s*([A-Za-z0-9_.\-]+\[[^\]=]*\][^=\s]*)\s*=", lines[int(where.group(1)) - 1])
    if key is None:
        return ""
    return f"; a name with an index must be quoted: write \"{key.group(1)}\" = ..."


def parse_study(data: dict[str, Any], name: str = "<study>", text: str = "", fmu_dir: str | None = None, *,
                label: str = "study file", place: Callable[[str], str] | None = None,
                fmi_version: int | None = None) -> Study:
    """Validate a study given as the dictionary of its TOML and expand its runs (``fmi_version``, checked by the
    caller, replaces the file's ``fmi``).

    ``label`` and ``place`` say where the settings come from in an error: the file's kind, and the section
    and key a study's own place (``stop_time``, ``[fixed] plant.m2``) stands for, when another file embeds
    them (a tuning file's ``[train]``).
    """
    def fail(where: str, msg: str) -> NoReturn:
        where = place(where) if place is not None else where
        raise StudyError(f"{label} {name}: {where}{': ' if where else ''}{msg}")

    for key in data:
        if key not in TOP_KEYS:
            fail(key, f"unknown key (allowed: {', '.join(sorted(TOP_KEYS))})")
    defaults = RunSpec()

    def names_list(key: str, allowed: Iterable[str]) -> list[str]:
        value = data.get(key)
        if not isinstance(value, list) or not value or not all(isinstance(v, str) for v in value):
            fail(key, f"{value!r} is not allowed: must be a non-empty list of names ({', '.join(allowed)})")
        for v in value:
            if v not in allowed:
                fail(key, f"{v!r} is not allowed: choose from {', '.join(allowed)}")
        if len(set(value)) != len(value):
            fail(key, f"{value!r} is not allowed: a name is listed twice")
        return list(value)

    controllers = names_list("controllers", list(registered_controllers()))
    scenarios = names_list("scenarios", list(SCENARIOS))

    def number(key: str, default: float) -> float:
        v = data.get(key, default)
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            fail(key, f"{v!r} is not allowed: must be a number")
        return float(v)

    stop_time = number("stop_time", defaults.stop_time)
    step = number("step", defaults.step)
    divergence_limit = number("divergence_limit", defaults.divergence_limit)
    coupling = data.get("coupling", defaults.coupling)
    if coupling not in COUPLINGS:
        fail("coupling", f"{coupling!r} is not allowed: choose one of {', '.join(COUPLINGS)}")
    delay = data.get(DELAY, defaults.tde_delay_steps)
    save_series = data.get("save_series", False)
    if not isinstance(save_series, bool):
        fail("save_series", f"{save_series!r} is not allowed: must be true or false")
    fmu_dir = fmu_dir or data.get("fmu_dir", FMU_DIR)
    if not isinstance(fmu_dir, str):
        fail("fmu_dir", f"{fmu_dir!r} is not allowed: must be a folder name")
    fmi = data.get("fmi", defaults.fmi_version) if fmi_version is None else fmi_version
    try:
        fmi = check_fmi_version(fmi)
    except ConfigError as exc:
        fail("fmi", str(exc).removeprefix("fmi = "))

    def section(key: str) -> dict[str, Any]:
        value = data.get(key, {})
        if not isinstance(value, dict):
            fail(f"[{key}]", "must be a table")
        return value

    def check_name(where: str, key: str) -> None:
        if key == DELAY:
            return
        comp, _, var = key.partition(".")
        if comp not in ("plant", "controller", "reference") or not var:
            fail(f"[{where}] {key}", "the name must be COMPONENT.VARIABLE with COMPONENT one of plant, controller, "
                                     "reference (or tde_delay_steps)")

    grid_raw = flatten_keys(section("grid"), is_leaf=lambda v: not isinstance(v, dict))
    grid: dict[str, list[Any]] = {}
    for key, values in grid_raw.items():
        check_name("grid", key)
        if not isinstance(values, list) or not values:
            fail(f"[grid] {key}", f"{values!r} is not allowed: must be a non-empty list of values")
        for v in values:
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                fail(f"[grid] {key}", f"{v!r} is not allowed: every value must be a finite number")
        if len(set(values)) != len(values):
            fail(f"[grid] {key}", f"{values!r} is not allowed: a value is listed twice")
        _same_unit(f"[grid] {key}", key, controllers, fail)
        grid[key] = [_typed(key, v, controllers) for v in values]

    fixed_raw = flatten_keys(section("fixed"), is_leaf=lambda v: not isinstance(v, dict))
    fixed: dict[str, float | int] = {}
    for key, v in fixed_raw.items():
        check_name("fixed", key)
        if key == DELAY:
            fail(f"[fixed] {key}", "set tde_delay_steps at the top level of the file")
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            fail(f"[fixed] {key}", f"{v!r} is not allowed: must be a finite number")
        if key in grid:
            fail(f"[fixed] {key}", "is also in [grid]")
        _same_unit(f"[fixed] {key}", key, controllers, fail)
        fixed[key] = _typed(key, v, controllers)

    mc = section("monte_carlo")
    distributions: list[Distribution] = []
    samples, seed, sampling = 1, 0, "none"
    if mc:
        samples = mc.get("samples", 0)
        if isinstance(samples, bool) or not isinstance(samples, int) or samples < 1:
            fail("[monte_carlo] samples", f"{samples!r} is not allowed: must be an integer >= 1")
        seed = mc.get("seed", 0)
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            fail("[monte_carlo] seed", f"{seed!r} is not allowed: must be an integer >= 0")
        sampling = mc.get("sampling", "random")
        if sampling not in ("random", "sobol"):
            fail("[monte_carlo] sampling", f"{sampling!r} is not allowed: choose random or sobol")
        params = flatten_keys({k: v for k, v in mc.items() if k not in MC_KEYS},
                          is_leaf=lambda v: not isinstance(v, dict) or any(d in v for d in DISTRIBUTIONS))
        for key, spec in params.items():
            where = f"[monte_carlo] {key}"
            check_name("monte_carlo", key)
            if key in grid or key in fixed:
                fail(where, "is also in [grid] or [fixed]")
            _distribution_spec = _distribution(key, spec, where, fail, controllers)
            if not _distribution_spec.relative:
                _same_unit(where, key, controllers, fail)
            distributions.append(_distribution_spec)
        if not distributions:
            fail("[monte_carlo]", "names no parameter: add e.g. plant.m2 = { uniform = [0.8, 1.2], relative = true }")
        if sampling == "sobol" and len(distributions) < 2:
            fail("[monte_carlo] sampling", "sobol needs at least two parameters")
    draws = _draw(distributions, samples, seed, sampling)

    study = Study(name, text, controllers, scenarios, stop_time, step, coupling, delay, divergence_limit,
                  save_series, fmu_dir, grid, distributions, samples, seed, sampling, fixed, draws, fmi_version=fmi)
    study.planned = _expand(study, fail)
    study.output = _output(data, study, fail)
    return study


def _output(data: dict[str, Any], study: Study, fail: Fail) -> OutputSelection:
    """The output selection of the saved series (``output_interval``, ``variables``, ``format``), checked against
    the study's runs: each variable must select a column of at least one of them."""
    from ..cosim import columns

    given = [k for k in OUTPUT_KEYS if k in data]
    if not given:
        return OutputSelection()
    if not study.save_series:
        fail(given[0], "is only allowed with save_series = true (it chooses what each run's saved file keeps)")
    variables = data.get("variables", [])
    if not isinstance(variables, list):
        fail("variables", f"{variables!r} is not allowed: must be a list of names, e.g. [\"plant.q\", "
                          "\"controller.*\"]")
    key = "output_interval"
    try:
        selection = OutputSelection(data.get(key), tuple(variables), data.get("format", "csv"))
        selection.stride(study.step)
        key = "variables"
        selection.keep(list(dict.fromkeys(c for p in study.planned for c in columns(p.spec))))
    except ConfigError as exc:
        where = "format" if str(exc).startswith("format") else key
        fail(where, str(exc).replace("--variables ", "").replace("output-interval = ", ""))
    return selection


def flatten_keys(table: dict[str, Any], is_leaf: Callable[[Any], bool], prefix: str = "") -> dict[str, Any]:
    """{"plant": {"m2": x}} and {"plant.m2": x} both as {"plant.m2": x}."""
    out: dict[str, Any] = {}
    for k, v in table.items():
        key = f"{prefix}{k}"
        if is_leaf(v):
            out[key] = v
        else:
            out.update(flatten_keys(v, is_leaf, f"{key}."))
    return out


def _typed(key: str, v: float | int, controllers: list[str]) -> float | int:
    """An integer parameter (or tde_delay_steps) stays an int if the value is whole; else a float."""
    integer = _integer(key, controllers)
    if integer and float(v).is_integer():
        return int(v)
    return v if integer else float(v)


def _integer(key: str, controllers: list[str]) -> bool:
    """Whether ``key`` is tde_delay_steps or an integer parameter of any listed controller's run."""
    return key == DELAY or any(p is not None and p.is_integer
                               for c in controllers for s in SCENARIOS for p in [find_parameter(key, c, s)])


def _same_unit(where: str, key: str, controllers: list[str], fail: Fail) -> None:
    """Refuse a controller parameter whose unit differs between the listed controllers (it means another thing)."""
    if not key.startswith("controller."):
        return
    units = {c: p.unit for c in controllers if (p := find_parameter(key, c, "sine")) is not None}
    if len(set(units.values())) > 1:
        listed = ", ".join(f"{u} in {c}" for c, u in units.items())
        fail(where, f"means different things for the listed controllers ({listed}): list them in separate studies")


Fail = Callable[[str, str], NoReturn]


def _distribution(key: str, spec: Any, where: str, fail: Fail, controllers: list[str]) -> Distribution:
    if not isinstance(spec, dict):
        fail(where, f"{spec!r} is not allowed: write e.g. {{ uniform = [lo, hi] }}, {{ normal = [mean, sd] }} or "
                    "{ lognormal = [mu, sigma] }")
    kinds = [d for d in DISTRIBUTIONS if d in spec]
    extra = set(spec) - set(DISTRIBUTIONS) - {"relative"}
    if len(kinds) != 1 or extra:
        fail(where, f"{spec!r} is not allowed: give exactly one of {', '.join(DISTRIBUTIONS)} (and relative)")
    kind = kinds[0]
    relative = spec.get("relative", False)
    if not isinstance(relative, bool):
        fail(where, f"relative = {relative!r} is not allowed: must be true or false")
    pair = spec[kind]
    label = f"{'relative ' if relative else ''}{kind} = {pair!r}"
    if (not isinstance(pair, list) or len(pair) != 2
            or any(isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x) for x in pair)):
        fail(where, f"{label} is not allowed: must be two finite numbers")
    a, b = float(pair[0]), float(pair[1])
    if kind == "uniform" and not a < b:
        fail(where, f"{label} is not allowed: lo must be < hi")
    if kind != "uniform" and not b > 0:
        fail(where, f"{label} is not allowed: the second number ({'sd' if kind == 'normal' else 'sigma'}) "
                    "must be > 0")
    if _integer(key, controllers):
        if kind != "uniform" or relative or not (a.is_integer() and b.is_integer()):
            fail(where, f"{label} is not allowed: an integer parameter takes an absolute uniform = [lo, hi] of "
                        "integers (every integer lo..hi equally likely)")
    return Distribution(key, kind, a, b, relative)


def _draw(distributions: list[Distribution], samples: int, seed: int, sampling: str) -> np.ndarray:
    """The sample matrix: random (a numpy Generator per parameter, seeded by (seed, its position in the file),
    so that the first n of more samples are the draws of n samples) or SALib's Sobol design."""
    if not distributions:
        return np.zeros((1, 0))
    if sampling == "sobol":
        from SALib.sample import sobol
        problem = sobol_problem(distributions)
        u = sobol.sample(problem, samples, calc_second_order=False, scramble=True, seed=seed)
        return np.column_stack([d.from_unit(np.clip(u[:, j], 1e-12, 1 - 1e-12))
                                for j, d in enumerate(distributions)])
    cols = []
    for j, d in enumerate(distributions):
        rng = np.random.default_rng([seed, j])  # one stream per parameter: more samples extend the same draws
        if d.kind == "uniform":
            cols.append(rng.integers(int(d.a), int(d.b) + 1, size=samples).astype(float) if d.name == DELAY
                        else rng.uniform(d.a, d.b, size=samples))
        elif d.kind == "normal":
            cols.append(rng.normal(d.a, d.b, size=samples))
        else:
            cols.append(rng.lognormal(d.a, d.b, size=samples))
    return np.column_stack(cols)


def sobol_problem(distributions: list[Distribution]) -> dict[str, Any]:
    """SALib's problem of the Sobol design: one unit-interval variable per parameter (mapped by inverse CDF)."""
    return {"num_vars": len(distributions), "names": [d.name for d in distributions],
            "bounds": [[0.0, 1.0]] * len(distributions)}


def _expand(study: Study, fail: Fail) -> list[PlannedRun]:
    """Every distinct run of the study as a PlannedRun (its RunSpec made, so validated, here)."""
    planned: list[PlannedRun] = []
    seen: set[str] = set()
    grid_points = list(itertools.product(*study.grid.values())) if study.grid else [()]
    n_samples = len(study.draws)
    for controller, scenario in itertools.product(study.controllers, study.scenarios):
        defaults = RunSpec(controller=controller, scenario=scenario).parameters()
        for point in grid_points:
            for s in range(n_samples):
                values: dict[str, float | int] = dict(zip(study.grid, point))
                for j, d in enumerate(study.distributions):
                    x = float(study.draws[s, j])
                    if _integer(d.name, study.controllers):
                        values[d.name] = int(x)
                    elif d.relative:
                        comp, _, var = d.name.partition(".")
                        default = defaults[comp].get(var)
                        if not isinstance(default, (int, float)):
                            fail(f"[monte_carlo] {d.name}", f"is not a parameter of {comp} for controller "
                                                            f"{controller}")
                        values[d.name] = x * default
                    else:
                        values[d.name] = x
                delay = int(values.pop(DELAY, study.tde_delay_steps))
                overrides = {**study.fixed, **values}
                try:
                    spec = RunSpec(controller=controller, scenario=scenario, stop_time=study.stop_time,
                                   step=study.step, tde_delay_steps=delay, coupling=study.coupling,
                                   overrides=overrides, divergence_limit=study.divergence_limit,
                                   fmi_version=study.fmi_version)
                except ConfigError as exc:
                    where = _culprit(str(exc), study)
                    fail(where, f"{controller} {scenario}{f' sample {s}' if study.distributions else ''}: {exc}")
                study.sample_ids.setdefault((controller, scenario, point), []).append(spec.run_id)
                if spec.run_id in seen:
                    continue
                seen.add(spec.run_id)
                varied = {k: (delay if k == DELAY else spec.overrides[k]) for k in study.varied}
                planned.append(PlannedRun(spec, s, varied))
    return planned


def _culprit(message: str, study: Study) -> str:
    """The section and key a RunSpec error message is about, if it names one."""
    for key in [*study.grid, *(d.name for d in study.distributions), *study.fixed]:
        comp, _, var = key.partition(".")
        if (f"{comp} parameter {var} " in message or f"{comp} has no parameter named {var!r}" in message
                or f"--set {key}" in message):
            section = "grid" if key in study.grid else "fixed" if key in study.fixed else "monte_carlo"
            return f"[{section}] {key}"
    return ""
