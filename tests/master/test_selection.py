"""The output selection: rows at t = k DT and the last, columns by name, vector name or pattern, one-line errors."""
from __future__ import annotations

import numpy as np
import pytest

from master.errors import ConfigError
from master.results.selection import OutputSelection, RowFilter, RowPlan, matches

COLUMNS = ["time", "reference.qd[1]", "reference.qd[2]", "plant.q[1]", "plant.q[2]", "plant.dq[1]", "plant.dq[2]",
           "tde.tau_delayed[1]", "controller.tau[1]", "controller.tau[2]", "controller.k_hat[1]"]


def _kept_rows(n: int, stride: int) -> list[int]:
    """The rows a file of a run of n rows keeps: 0, stride, 2 stride, ... and n - 1, each once."""
    return sorted(set(range(0, n, stride)) | {n - 1})


@pytest.mark.parametrize("n, stride, blocks", [(501, 30, [501]), (501, 30, [7, 1, 13, 480]), (500, 1, [100] * 5),
                                               (1, 5, [1]), (21, 5, [5, 5, 5, 5, 1]), (22, 7, [3] * 7 + [1]),
                                               (10, 20, [4, 6]), (3000, 10, [1000, 1000, 1000])])
def test_the_filter_keeps_every_strideth_row_and_the_last_whatever_the_blocks(n, stride, blocks):
    data = np.arange(n * 3, dtype=float).reshape(n, 3)
    f = RowFilter(RowPlan(stride, (0, 2)))
    parts, k = [], 0
    for size in blocks:
        parts.append(f.take(data[k:k + size]))
        k += size
    assert k == n
    parts.append(f.finish())
    got = np.concatenate([p for p in parts if len(p)])
    assert np.array_equal(got, data[_kept_rows(n, stride)][:, [0, 2]])
    assert RowPlan(stride).rows_written(n) == len(_kept_rows(n, stride))


def test_rows_written_of_no_rows_is_zero_and_of_a_full_plan_every_row():
    assert RowPlan(10).rows_written(0) == 0 and RowPlan().rows_written(20001) == 20001
    assert RowPlan(10).rows_written(20001) == 2001  # t = 0, 0.01, ..., 20 s: the last is a multiple
    assert RowPlan(30).rows_written(501) == 18


@pytest.mark.parametrize("name, expected", [
    ("plant.q[1]", ["plant.q[1]"]),
    ("plant.q", ["plant.q[1]", "plant.q[2]"]),
    ("controller.*", ["controller.tau[1]", "controller.tau[2]", "controller.k_hat[1]"]),
    ("plant.*[2]", ["plant.q[2]", "plant.dq[2]"]),
    ("plant.q[*]", ["plant.q[1]", "plant.q[2]"]),
    ("*.tau*", ["tde.tau_delayed[1]", "controller.tau[1]", "controller.tau[2]"]),
    ("plant.q?1]", ["plant.q[1]"]),
    ("plant.q1", []),
    ("plant.[q]*", []),  # brackets are literal, not a character class
])
def test_a_name_selects_the_column_the_vector_or_what_the_pattern_matches(name, expected):
    assert sorted(COLUMNS[j] for j in matches(name, COLUMNS)) == sorted(expected)


def test_the_kept_columns_start_with_time_and_keep_the_runs_order():
    sel = OutputSelection(variables=("controller.tau", "plant.q[2]", "plant.q"))
    assert RowPlan(1, sel.keep(COLUMNS)).columns(COLUMNS) == ["time", "plant.q[1]", "plant.q[2]",
                                                             "controller.tau[1]", "controller.tau[2]"]
    assert OutputSelection().keep(COLUMNS) is None and OutputSelection().plan(COLUMNS, 1e-3).full


def test_an_unknown_name_is_one_line_with_the_nearest_one():
    with pytest.raises(ConfigError) as exc:
        OutputSelection(variables=("controller.k_hatt",)).keep(COLUMNS)
    message = str(exc.value)
    assert message.startswith("--variables controller.k_hatt is not allowed: it names no recorded column; "
                              "did you mean controller.k_hat? ") and "\n" not in message
    assert OutputSelection(variables=("controller.k_hatt",)).keep(COLUMNS, strict=False) == (0,)


@pytest.mark.parametrize("dt, step, stride", [(0.01, 1e-3, 10), (0.003, 1e-3, 3), (1e-3, 1e-3, 1), (0.1, 2e-3, 50),
                                              (0.7, 0.1, 7)])
def test_the_interval_in_steps(dt, step, stride):
    assert OutputSelection(dt).stride(step) == stride


@pytest.mark.parametrize("dt", [0.0025, 0.0005, 0.0101])
def test_an_interval_that_is_no_multiple_of_the_step_is_refused(dt):
    with pytest.raises(ConfigError, match=rf"^output-interval = {dt!r} is not allowed: must be a whole multiple of "
                                          r"the step h = 0.001 s \(e.g. 0.01\)$"):
        OutputSelection(dt).stride(1e-3)


@pytest.mark.parametrize("kw, message", [({"interval": 0.0}, "output-interval = 0.0 is not allowed"),
                                         ({"interval": float("nan")}, "output-interval = nan is not allowed"),
                                         ({"format": "xlsx"}, "format = 'xlsx' is not allowed: choose one of csv, "
                                                              "parquet"),
                                         ({"variables": ("",)}, "variables = [''] is not allowed")])
def test_bad_values_are_refused_when_made(kw, message):
    with pytest.raises(ConfigError, match=message.replace("(", r"\(").replace("[", r"\[")):
        OutputSelection(**kw)


def test_the_selection_as_data_and_back():
    sel = OutputSelection(0.01, ("plant.q", "controller.*"), "parquet")
    assert sel.to_dict() == {"output_interval": 0.01, "variables": ["plant.q", "controller.*"], "format": "parquet"}
    assert OutputSelection.from_dict(sel.to_dict()) == sel and not sel.is_default
    assert OutputSelection().to_dict() == {"output_interval": None, "variables": None, "format": "csv"}
    assert OutputSelection.from_dict(OutputSelection().to_dict()).is_default
