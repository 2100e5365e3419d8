"""What a run's data file holds, as fmpy's ``output_interval`` and output variables choose it, and its format.

An :class:`OutputSelection` names

- ``interval`` DT [s]: the file holds the rows at t = k DT (k = 0, 1, ...) and the run's last row; DT is a
  whole multiple of the communication step h (None: every communication point);
- ``variables``: the columns, each ``component.variable`` with its index (``plant.q[1]``), without it
  (``plant.q``: ``plant.q[1]`` and ``plant.q[2]``) or a shell-style pattern (``controller.*``,
  ``plant.*[2]``; ``*`` and ``?`` are wildcards, brackets are literal); ``time`` is always kept, and the
  columns keep the run's order (empty: every column);
- ``format``: ``csv`` (:mod:`master.results.csv_file`) or ``parquet`` (the same values, the units in the
  schema's metadata, :mod:`master.results.data_file`).

Only what is written is thinned: the run, its metrics and its figure see every row.
:meth:`OutputSelection.plan` checks a selection against a run's columns and step (a
:class:`master.errors.ConfigError` of one line) and gives the :class:`RowPlan` the writers follow.
This module imports only numpy, like the output process that uses it.
"""
from __future__ import annotations

import dataclasses
import difflib
import fnmatch
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ..errors import ConfigError

FORMATS = ("csv", "parquet")
SUFFIXES = {"csv": ".csv", "parquet": ".parquet"}


@dataclasses.dataclass(frozen=True)
class RowPlan:
    """The rows and columns a data file keeps of a run's table: every ``stride``-th row from the first, and the
    last row; the columns ``keep`` (indices in the run's order, ``time`` first; None: all). ``format``: csv or
    parquet."""

    stride: int = 1
    keep: tuple[int, ...] | None = None
    format: str = "csv"

    @property
    def full(self) -> bool:
        """Whether every row and every column is kept."""
        return self.stride == 1 and self.keep is None

    def columns(self, columns: Sequence[str]) -> list[str]:
        """The names of the columns kept of the run's ``columns``."""
        return list(columns) if self.keep is None else [columns[j] for j in self.keep]

    def rows_written(self, rows: int) -> int:
        """How many of a run's first ``rows`` rows the file holds: those at multiples of the stride and the last."""
        if rows <= 0:
            return 0
        return -(-rows // self.stride) + (1 if (rows - 1) % self.stride else 0)


class RowFilter:
    """The rows of a :class:`RowPlan`, taken chunk by chunk from a run's table as it is written.

    :meth:`take` returns the kept rows (and columns) of the next chunk; :meth:`finish` the run's last row if
    it is not a kept one (the file always ends with the last row the run completed).
    """

    def __init__(self, plan: RowPlan) -> None:
        self.plan = plan
        self._next = 0  # the index in the run of the next chunk's first row
        self._last: np.ndarray | None = None  # the last row seen, while it is not written

    def take(self, chunk: np.ndarray) -> np.ndarray:
        stride, keep = self.plan.stride, self.plan.keep
        k0, n = self._next, len(chunk)
        self._next += n
        rows = chunk if stride == 1 else chunk[(-k0) % stride::stride]
        if n:
            self._last = None if (k0 + n - 1) % stride == 0 else chunk[-1:].copy()
        return rows if keep is None else rows[:, keep]

    def finish(self) -> np.ndarray:
        last, self._last = self._last, None
        if last is None:
            return np.empty((0, 0 if self.plan.keep is None else len(self.plan.keep)))
        return last if self.plan.keep is None else last[:, self.plan.keep]


@dataclasses.dataclass(frozen=True)
class OutputSelection:
    """The output interval [s], variables and format of a run's data file (see the module docstring).

    Raises :class:`ConfigError` for a value that is not allowed; names and the interval are checked against a
    run by :meth:`plan`.
    """

    interval: float | None = None
    variables: tuple[str, ...] = ()
    format: str = "csv"

    def __post_init__(self) -> None:
        dt = self.interval
        if dt is not None and (isinstance(dt, bool) or not isinstance(dt, (int, float)) or not math.isfinite(dt)
                               or dt <= 0):
            raise ConfigError(f"output-interval = {dt!r} is not allowed: must be a finite number > 0 [s]")
        if self.format not in FORMATS:
            raise ConfigError(f"format = {self.format!r} is not allowed: choose one of {', '.join(FORMATS)}")
        names = tuple(self.variables)
        if not all(isinstance(v, str) and v.strip() for v in names):
            raise ConfigError(f"variables = {list(names)!r} is not allowed: give names such as plant.q, "
                              "controller.tau[1] or controller.*")
        object.__setattr__(self, "variables", names)
        object.__setattr__(self, "interval", None if dt is None else float(dt))

    @property
    def is_default(self) -> bool:
        """Every row, every column, CSV: the file of a run without output options."""
        return self == OutputSelection()

    @property
    def suffix(self) -> str:
        return SUFFIXES[self.format]

    def to_dict(self) -> dict[str, Any]:
        """As plain data (the sidecar's ``output``): ``output_interval`` (None: every step), ``variables`` (None:
        every column) and ``format``."""
        return {"output_interval": self.interval, "variables": list(self.variables) or None, "format": self.format}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> OutputSelection:
        return cls(d.get("output_interval"), tuple(d.get("variables") or ()), d.get("format", "csv"))

    def stride(self, step: float) -> int:
        """The output interval in steps of ``step`` [s] (1 without an interval); ConfigError unless a whole
        multiple of it."""
        if self.interval is None:
            return 1
        n = self.interval / step
        if n < 1.0 - 1e-9 or abs(n - round(n)) > 1e-9 * max(1.0, n):
            raise ConfigError(f"output-interval = {self.interval!r} is not allowed: must be a whole multiple of the "
                              f"step h = {step!r} s (e.g. {10 * step:g})")
        return int(round(n))

    def keep(self, columns: Sequence[str], strict: bool = True) -> tuple[int, ...] | None:
        """The indices of the columns selected of a run's ``columns`` (``time`` first, in the run's order; None:
        all). ``strict``: a name that selects nothing is a ConfigError with the nearest column's name."""
        if not self.variables:
            return None
        kept = {0}
        for name in self.variables:
            hits = matches(name, columns)
            if not hits and strict:
                raise ConfigError(unknown_variable(name, columns))
            kept.update(hits)
        return tuple(sorted(kept))

    def plan(self, columns: Sequence[str], step: float, strict: bool = True) -> RowPlan:
        """The :class:`RowPlan` of this selection for a run with ``columns`` and step ``step`` [s]."""
        return RowPlan(self.stride(step), self.keep(columns, strict), self.format)


def matches(name: str, columns: Sequence[str]) -> set[int]:
    """The indices of the ``columns`` that ``name`` selects: the column itself, every index of a vector
    (``plant.q``), or the columns that match a shell-style pattern (brackets literal)."""
    if name in columns:
        return {columns.index(name)}
    hits = {j for j, c in enumerate(columns) if c.partition("[")[0] == name}
    if hits or not any(ch in name for ch in "*?"):
        return hits
    pattern = name.replace("[", "[[]")
    return {j for j, c in enumerate(columns) if fnmatch.fnmatchcase(c, pattern)}


def unknown_variable(name: str, columns: Sequence[str]) -> str:
    """The one-line error for a ``--variables`` name that selects no column, with the nearest name."""
    candidates = list(dict.fromkeys([*columns, *(c.partition("[")[0] for c in columns)]))
    near = difflib.get_close_matches(name, candidates, n=1, cutoff=0.6)
    hint = f"did you mean {near[0]}? " if near else ""
    components = ", ".join(dict.fromkeys(c.partition(".")[0] for c in columns[1:]))
    return (f"--variables {name} is not allowed: it names no recorded column; {hint}"
            f"give component.variable ({components}), with or without an index, or a pattern such as "
            f"controller.*")
