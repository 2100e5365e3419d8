"""The units of every table cable-cosim writes, in the FMI spelling of the FMUs' modelDescription.xml.

- A run's CSV (or Parquet file): its JSON sidecar's ``units`` maps every column to its unit
  (``"time": "s"``, ``"plant.q[1]": "rad"``, ``"controller.tau[1]": "N.m"``), read from the
  modelDescriptions of the loop's four FMUs (:func:`column_units`): CablePlant, the controller,
  Reference (``reference.*``) and TdeDelay (``tde.*``, the FMU of the master's TDE buffer).
- A table of runs (``runs.csv`` of a study, ``metrics.csv`` of compare, ``trials.csv`` of a tune):
  ``<stem>.units.json`` beside it (:func:`write_units`) maps each column to its unit, null for a
  column of text (:func:`table_units`): metric units from :data:`master.results.metrics.METRICS`,
  parameter units from the parameter specs.

Units are written as in modelDescription.xml: ``N.m``, ``rad/s2``, ``kg.m2``, ``1`` for a number
without dimension.
"""
from __future__ import annotations

import functools
import json
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from ..config import RunSpec, find_parameter
from ..registry import controllers as registered
from .metrics import METRICS

#: the FMU (model identifier) of each component of a run's columns, but the controller's
SIGNAL_FMUS = {"plant": "CablePlant", "reference": "Reference", "tde": "TdeDelay"}
#: the columns of a table of runs that hold text, not quantities
TEXT_COLUMNS = ("run_id", "controller", "scenario", "status", "message")


def fmi_spelling(unit: str) -> str:
    """A unit as printed in figures and reports (``N·m``, ``rad/s²``, ``c̄₂``) in the FMI spelling (``N.m``,
    ``rad/s2``, ``c_bar_2``)."""
    return unit.replace("·", ".").replace("²", "2").replace("c̄₂", "c_bar_2")


def fmu_units(path: Path | str) -> dict[str, str | None]:
    """Variable name -> unit (None if it declares none) of the FMU ``path``'s modelDescription.xml.

    Read with fmpy once per file and version of it (the file's size and modification time) in a process.
    """
    path = Path(path).resolve()
    st = path.stat()
    return dict(_fmu_units(str(path), st.st_mtime_ns, st.st_size))


@functools.lru_cache(maxsize=32)
def _fmu_units(path: str, mtime_ns: int, size: int) -> tuple[tuple[str, str | None], ...]:
    from fmpy import read_model_description

    md = read_model_description(path, validate=False)
    return tuple((v.name, v.unit or (v.declaredType.unit if v.declaredType is not None else None) or None)
                 for v in md.modelVariables)


def loop_fmus(spec: RunSpec) -> dict[str, str]:
    """Component -> the model identifier of the FMU whose variables are its columns (``controller``: the spec's)."""
    return {**SIGNAL_FMUS, "controller": spec.controller_spec.fmu}


def missing_signal_fmus(fmu_dir: Path | str) -> list[str]:
    """Reference and TdeDelay if their files are not in ``fmu_dir``: the master's loop evaluates both in the
    process, but the units of their columns are read from their FMUs, so a command builds them too."""
    return [name for name in ("Reference", "TdeDelay") if not (Path(fmu_dir) / f"{name}.fmu").is_file()]


def column_units(columns: Sequence[str], fmu_dir: Path | str, spec: RunSpec) -> dict[str, str | None]:
    """The unit of each of a run's ``columns`` (``time``, ``component.variable``), in their order, from the
    modelDescriptions of the loop's FMUs in ``fmu_dir`` (:func:`loop_fmus`)."""
    fmus = loop_fmus(spec)
    units: dict[str, str | None] = {}
    for column in columns:
        if column == "time":
            units[column] = "s"
            continue
        component, _, variable = column.partition(".")
        path = Path(fmu_dir) / f"{fmus[component]}.fmu"
        try:
            declared = fmu_units(path)
        except Exception as exc:  # fmpy raises what the zip or XML reader raised
            from ..errors import ConfigError
            raise ConfigError(f"{path} is not a readable FMU ({exc}): 'cable-cosim build --force' builds it "
                              "again") from None
        if variable not in declared:
            raise KeyError(f"{path.name} has no variable {variable!r} (column {column})")
        units[column] = declared[variable]
    return units


def metric_unit(metric: str, controllers: Iterable[str] = ()) -> str:
    """The unit of a metric (with or without its joint index); the adaptive gain's depends on the law: for
    ``k_hat_*`` it names the unit of each adaptive law in ``controllers`` (default: every registered one)."""
    base = metric.partition("[")[0]
    if not base.startswith("k_hat"):
        return fmi_spelling(METRICS[base][0])
    listed = list(controllers) or list(registered())
    per_law = [(c, u) for c in listed if (u := _output_unit(c, "k_hat")) is not None]
    if len({u for _, u in per_law}) == 1:
        return per_law[0][1]
    return ", ".join(f"{u} for {c}" for c, u in per_law)


def _output_unit(controller: str, name: str) -> str | None:
    for base, _, unit in registered()[controller].law.OUTPUTS:
        if base == name:
            return unit
    return None


def parameter_unit(name: str, controllers: Iterable[str], scenarios: Iterable[str] = ("sine", "triangle")) -> str:
    """The unit of a varied parameter (a ``--set`` name, or ``tde_delay_steps``) in the runs of ``controllers``:
    one unit, or ``"<unit> for <controller>, ..."`` where the listed laws give it different units."""
    if name == "tde_delay_steps":
        return "steps"
    found: dict[str, str] = {}
    for c in controllers:
        for s in scenarios:
            p = find_parameter(name, c, s)
            if p is not None:
                found.setdefault(c, p.unit)
    if not found:
        raise KeyError(f"no parameter named {name} in the runs of {', '.join(controllers)}")
    if len(set(found.values())) == 1:
        return next(iter(found.values()))
    return ", ".join(f"{u} for {c}" for c, u in found.items())


def table_units(columns: Sequence[str], controllers: Iterable[str], scenarios: Iterable[str] = ("sine", "triangle"),
                extra: Mapping[str, str | None] | None = None) -> dict[str, str | None]:
    """The unit of each column of a table of runs (runs.csv, metrics.csv, trials.csv), in order.

    Text columns (:data:`TEXT_COLUMNS`) and ``joint`` have None; ``wall_s`` is in s; a metric
    (``rms_e_steady[1]`` or ``rms_e_steady``) has :func:`metric_unit`; a parameter (``plant.m2``,
    ``tde_delay_steps``) has :func:`parameter_unit` over ``controllers`` and ``scenarios``. ``extra`` gives
    the units of a table's own columns; any other column raises KeyError.
    """
    listed, on = list(controllers), list(scenarios)
    units: dict[str, str | None] = {}
    for column in columns:
        base = column.partition("[")[0]
        if extra is not None and column in extra:
            units[column] = extra[column]
        elif column in TEXT_COLUMNS or column == "joint":
            units[column] = None
        elif column == "wall_s":
            units[column] = "s"
        elif base in METRICS:
            units[column] = metric_unit(column, listed)
        elif "." in column or column == "tde_delay_steps":
            units[column] = parameter_unit(column, listed, on)
        else:
            raise KeyError(f"column {column!r} has no known unit: give it in extra")
    return units


def units_path(table: Path | str) -> Path:
    """Where the units of the table ``table`` (``runs.csv``) are: ``runs.units.json`` beside it."""
    table = Path(table)
    return table.with_name(f"{table.stem}.units.json")


def write_units(table: Path | str, units: Mapping[str, str | None]) -> Path:
    """Write ``<stem>.units.json`` beside the table ``table``: ``{"table": name, "units": {column: unit}}``."""
    from .files import atomic_write

    path = units_path(table)
    body: dict[str, Any] = {"table": Path(table).name, "units": dict(units)}
    atomic_write(path, lambda f: json.dump(body, f, indent=2))
    return path


def read_units(table: Path | str) -> dict[str, str | None]:
    """The units of a table written with :func:`write_units`."""
    return json.loads(units_path(table).read_text())["units"]

