"""A run's data file, written chunk by chunk as the run proceeds: CSV or Parquet, thinned by a row plan.

:class:`DataWriter` takes the run's full-rate rows and writes those of its
:class:`master.results.selection.RowPlan`:

- CSV: the header, then each chunk's rows as :func:`master.results.csv_file.format_rows` formats them
  (every float exactly);
- Parquet: one float64 column per kept column, in row groups of up to :data:`ROW_GROUP` rows (pyarrow),
  each field with its unit in the field metadata (``unit``) and every unit in the schema metadata
  (``units``, JSON ``{column: unit}``). The values are those of the CSV, bit for bit.

:func:`read_table` reads either back into a pandas DataFrame. This module imports only numpy (pyarrow at
first use), so that the output process of ``cable-cosim run`` can be forked before the command's imports.
"""
from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import DependencyError
from .csv_file import csv_header, csv_writer, format_rows
from .selection import RowFilter, RowPlan

ROW_GROUP = 65_536  # rows per Parquet row group


def parquet_module() -> Any:
    """``pyarrow.parquet``, imported at the first call; DependencyError if it cannot be imported."""
    try:
        import pyarrow.parquet
    except ImportError as exc:
        raise DependencyError(f"pyarrow.parquet, which writes --format parquet, cannot be imported ({exc}); "
                              "install pyarrow with: python -m pip install pyarrow") from None
    return pyarrow.parquet


class DataWriter:
    """The data file ``path`` of a run with ``columns``, written as the rows come (:meth:`write`, :meth:`close`).

    ``plan``: the rows, columns and format kept (default: every row and column, CSV); ``units``: the unit of
    each column (a Parquet file carries them). ``rows`` counts the rows written.
    """

    def __init__(self, path: Path | str, columns: Sequence[str], plan: RowPlan | None = None,
                 units: Mapping[str, str | None] | None = None) -> None:
        self.path = Path(path)
        self.plan = plan or RowPlan()
        self.columns = self.plan.columns(columns)
        self._filter = None if self.plan.full else RowFilter(self.plan)
        self.rows = 0
        self._pending: list[np.ndarray] = []
        self._pending_rows = 0
        self._parquet: Any = None
        self._f: Any = None
        if self.plan.format == "parquet":
            pq = parquet_module()
            import pyarrow as pa

            units = dict(units or {})
            fields = [pa.field(c, pa.float64(), metadata={"unit": units.get(c) or ""}) for c in self.columns]
            meta = {"units": json.dumps({c: units.get(c) for c in self.columns})}
            self._schema = pa.schema(fields, metadata=meta)
            self._parquet = pq.ParquetWriter(str(self.path), self._schema)
        else:
            csv_writer()  # a missing CSV writer fails here, before the loop
            self._f = open(self.path, "w", newline="")
            self._f.write(csv_header(self.columns))

    def write(self, chunk: np.ndarray) -> None:
        """The next rows of the run (full rate, every column)."""
        rows = chunk if self._filter is None else self._filter.take(chunk)
        self._put(rows)

    def close(self) -> None:
        """Write the run's last row if the plan did not keep it, and close the file."""
        if self._filter is not None:
            self._put(self._filter.finish())
        if self._parquet is not None:
            self._flush()
            self._parquet.close()
        else:
            self._f.close()

    def abort(self) -> None:
        """Close the file without writing what is pending (after an error; the file is then incomplete)."""
        for f in (self._f, self._parquet):
            try:
                if f is not None:
                    f.close()
            except Exception:
                pass
        self._f = self._parquet = None

    def _put(self, rows: np.ndarray) -> None:
        if not len(rows):
            return
        self.rows += len(rows)
        if self._parquet is None:
            self._f.write(format_rows(rows))
            return
        self._pending.append(np.array(rows, dtype=np.float64))
        self._pending_rows += len(rows)
        if self._pending_rows >= ROW_GROUP:
            self._flush()

    def _flush(self) -> None:
        if not self._pending:
            return
        import pyarrow as pa

        data = np.concatenate(self._pending)
        self._pending, self._pending_rows = [], 0
        columns = np.ascontiguousarray(data.T)
        arrays = [pa.Array.from_buffers(pa.float64(), len(data), [None, pa.py_buffer(c)]) for c in columns]
        self._parquet.write_batch(pa.RecordBatch.from_arrays(arrays, schema=self._schema))


def write_table(path: Path | str, columns: Sequence[str], data: np.ndarray, plan: RowPlan | None = None,
                units: Mapping[str, str | None] | None = None, block_rows: int = 1000) -> int:
    """Write a whole table into the data file ``path`` (:class:`DataWriter`); return the rows written."""
    writer = DataWriter(path, columns, plan, units)
    try:
        for k0 in range(0, len(data), block_rows):
            writer.write(data[k0:k0 + block_rows])
    finally:
        writer.close()
    return writer.rows


def read_table(path: Path | str, columns: Sequence[str] | None = None) -> Any:
    """A data file (``.csv`` or ``.parquet``) as a pandas DataFrame, every float exactly as written; ``columns``:
    only those."""
    import pandas as pd

    from .csv_file import read_csv

    path = Path(path)
    if path.suffix == ".parquet":
        return pd.read_parquet(path, columns=list(columns) if columns is not None else None)
    if columns is None:
        return read_csv(path)
    kw: dict[str, Any] = {} if int(pd.__version__.split(".")[0]) >= 3 else {"float_precision": "round_trip"}
    return pd.read_csv(path, usecols=list(columns), **kw)[list(columns)]


def data_columns(path: Path | str) -> list[str]:
    """The column names of a data file (its CSV header or Parquet schema), read without its rows."""
    path = Path(path)
    if path.suffix == ".parquet":
        return list(parquet_module().read_schema(str(path)).names)
    with open(path, newline="") as f:
        return f.readline().rstrip("\r\n").split(",")


def parquet_units(path: Path | str) -> dict[str, str | None]:
    """The units a Parquet data file carries in its schema metadata."""
    schema = parquet_module().read_schema(str(path))
    return json.loads(schema.metadata[b"units"])
