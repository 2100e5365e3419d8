"""The results CSV: ``time`` first, then ``component.variable`` columns, one row per communication point.

Each float is written as the shortest decimal text that reads back to the same double
(:func:`format_rows`), so the CSV holds the run's values exactly; :func:`read_csv` reads them
back exactly. This module imports only numpy (pyarrow and pandas at first use), so that the
output process of ``cable-cosim run`` can be forked before the command's other imports.
"""
from __future__ import annotations

import functools
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import DependencyError


def format_rows(chunk: np.ndarray) -> str:
    """The CSV rows of a 2-D float chunk: each value as the shortest decimal text that reads back to the same
    double (the digits of Python's ``repr``), ``nan``, ``inf`` and ``-inf`` for the others.

    pyarrow's CSV writer formats them (about 4 us a row of 35 values, against 14 us for ``%`` with ``%.17g``);
    it is imported at the first call. The columns reach it as buffers (``pa.array`` of an ndarray would
    import pandas).
    """
    rows, cols = chunk.shape
    if not rows:
        return ""
    csv = csv_writer()
    import pyarrow as pa

    columns = np.ascontiguousarray(chunk.T, dtype=np.float64)
    arrays = [pa.Array.from_buffers(pa.float64(), rows, [None, pa.py_buffer(c)]) for c in columns]  # no copy
    batch = pa.RecordBatch.from_arrays(arrays, names=_column_names(cols))
    out = pa.BufferOutputStream()
    csv.write_csv(batch, out, csv.WriteOptions(include_header=False))
    return out.getvalue().to_pybytes().decode("ascii")


def csv_writer() -> Any:
    """The module that formats the CSV's rows (``pyarrow.csv``), imported at the first call.

    Raises :class:`master.errors.DependencyError` if it cannot be imported, which the commands check
    before they run anything.
    """
    try:
        import pyarrow.csv
    except ImportError as exc:
        raise DependencyError(f"pyarrow, which writes the results CSV, cannot be imported ({exc}); "
                              "install it with: python -m pip install pyarrow") from None
    return pyarrow.csv


@functools.lru_cache(maxsize=4)
def _column_names(cols: int) -> list[str]:
    return [str(i) for i in range(cols)]


def csv_header(columns: Sequence[str]) -> str:
    """The results CSV's header line: the column names, comma-separated."""
    return ",".join(columns) + "\n"


def read_csv(path: Path | str) -> Any:
    """Read a results CSV into a DataFrame, every float exactly as written."""
    import pandas as pd
    if int(pd.__version__.split(".")[0]) >= 3:  # pandas 3 parses round-trip by default
        return pd.read_csv(path)
    return pd.read_csv(path, float_precision="round_trip")
