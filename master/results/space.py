"""The disk space a command's results need: estimated up front, checked before anything runs, and the one-line
error of a disk that fills up while they are written.

A run's data file holds rows x columns values: a CSV about :data:`CSV_BYTES` bytes a value (the shortest
decimal that reads back to the double, and its comma: 19.1 on average for the 20 s default run), a Parquet
file at most 8 (float64, before compression); the sidecar and the figure add :data:`EXTRA_BYTES` at most.
Results are written into a private folder of the results folder and renamed into place only when complete
(:class:`master.results.files.RunDir`), so a disk that fills up leaves every earlier result as it was.
"""
from __future__ import annotations

import dataclasses
import errno
import shutil
from collections.abc import Iterable
from pathlib import Path

from ..errors import ConfigError

CSV_BYTES = 20  # bytes a value in a CSV, rounded up from the default run's 19.1
PARQUET_BYTES = 8  # float64, uncompressed
EXTRA_BYTES = 400_000  # a run's sidecar and figure, at most


class NoSpace(ConfigError):
    """The results do not fit on the disk (the message is the command's one line)."""


@dataclasses.dataclass(frozen=True)
class Need:
    """The space results need: ``files`` data files of ``rows`` x ``columns`` values each (on average) in
    ``fmt``, and ``extra`` bytes (sidecars, figures)."""

    rows: int
    columns: int
    fmt: str = "csv"
    files: int = 1
    extra: int = EXTRA_BYTES

    @property
    def per_value(self) -> int:
        return CSV_BYTES if self.fmt == "csv" else PARQUET_BYTES

    @property
    def bytes(self) -> int:
        return self.files * self.rows * self.columns * self.per_value + self.extra

    def text(self) -> str:
        """``about 13.4 MB (20001 rows x 35 columns x 20 bytes a value, and the sidecar and figure)``."""
        runs = f"{self.files} runs of " if self.files > 1 else ""
        return (f"about {size(self.bytes)} ({runs}{self.rows} rows x {self.columns} columns x {self.per_value} "
                f"bytes a value, and the sidecar{'s' if self.files > 1 else ''} and figures)")

    @classmethod
    def total(cls, needs: Iterable[Need], extra: int = 0) -> Need:
        """One Need for several runs' files: their rows x columns on average, their extras summed."""
        needs = list(needs)
        values = sum(n.rows * n.columns for n in needs)
        rows = max(n.rows for n in needs)
        return cls(rows, max(1, round(values / rows / len(needs))), needs[0].fmt, len(needs),
                   sum(n.extra for n in needs) + extra)


def size(n: float) -> str:
    """Bytes as ``13.4 MB`` (powers of 1000)."""
    for unit in ("B", "kB", "MB", "GB"):
        if n < 1000 or unit == "GB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1000
    return f"{n:.1f} TB"  # pragma: no cover - the loop returns at GB


def free_bytes(folder: Path | str) -> int:
    """The space free for this process in ``folder``, or in its nearest existing parent if it does not exist."""
    p = Path(folder).resolve()
    existing = next(a for a in (p, *p.parents) if a.exists())
    return shutil.disk_usage(existing).free


def check_space(folder: Path | str, need: Need, kept: str = "nothing was written") -> None:
    """Raise :class:`NoSpace` (one line) if ``need`` does not fit in the free space of ``folder``."""
    free = free_bytes(folder)
    if free < need.bytes:
        raise NoSpace(f"No space left on device: {folder} has {size(free)} free and the results need {need.text()}; "
                      f"{kept}, the earlier results there are kept")


def is_no_space(exc: BaseException) -> bool:
    """Whether ``exc`` is the error of a full disk (or an exceeded quota)."""
    return isinstance(exc, OSError) and exc.errno in (errno.ENOSPC, errno.EDQUOT)


def no_space(folder: Path | str, need: Need, kept: str) -> NoSpace:
    """The one-line error of a disk that filled up while ``folder``'s results were written; ``kept``: what of
    them is complete."""
    return NoSpace(f"No space left on device while writing into {folder}: the results need {need.text()}; {kept}")
