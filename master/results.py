"""Results of a run: CSV, configuration sidecar, summary metrics, figures.

CSV: first column ``time``, then ``component.variable`` columns, one row per
communication point including t = 0, floats written with 17 significant
digits (``%.17g``) so that they read back bit for bit. Files are written to a
temporary name in the same folder and renamed, so a reader never sees a half
written file; a failed run still writes the rows it completed.
"""
from __future__ import annotations

import dataclasses
import json
import os
import platform
import sys
import tempfile
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from fmu_support.paramspec import flat_dict

from .figures import plot_tracking_error
from .metrics import joint_metrics


def atomic_write(path: Path, write) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "w", newline="") as f:
            write(f)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def write_csv(path: Path, columns: list[str], data: np.ndarray) -> None:
    def w(f):
        f.write(",".join(columns) + "\n")
        if len(data):
            np.savetxt(f, data, fmt="%.17g", delimiter=",")
    atomic_write(path, w)


def read_csv(path: Path):
    """Read a results CSV into a DataFrame, every float exactly as written."""
    import pandas as pd
    if int(pd.__version__.split(".")[0]) >= 3:  # pandas 3 parses round-trip by default
        return pd.read_csv(path)
    return pd.read_csv(path, float_precision="round_trip")


def versions() -> dict[str, str]:
    out = {"python": sys.version.split()[0], "platform": platform.platform()}
    for pkg in ("cable-cosim", "fmpy", "pythonfmu", "numpy", "pandas"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = "not installed"
    return out


def tracking_metrics(result) -> dict[str, Any]:
    """The run summary: RMS of e = qd - q per joint over the steady phase and the whole run, torque peaks.

    The definitions are those of :mod:`master.metrics`. A metric over an empty
    stretch (e.g. the steady phase of a run shorter than 2 s) is None, so that
    the JSON sidecar stays strict JSON.
    """
    if not len(result.data):
        return {}
    table = {name: result.data[:, j] for j, name in enumerate(result.columns)}
    out: dict[str, Any] = {}
    for i in (1, 2):
        m = joint_metrics(table, i, None)
        out[f"rms_e_steady[{i}]"] = m["rms_e_steady"]
        out[f"rms_e_all[{i}]"] = m["rms_e"]
        out[f"max_abs_e_steady[{i}]"] = m["max_abs_e_steady"]
        out[f"max_abs_tau[{i}]"] = m["max_abs_tau"]
    return out


def sidecar(result, csv_name: str, metrics: dict[str, Any]) -> dict[str, Any]:
    """The JSON sidecar of a run: status, configuration, parameter values, versions, timing and ``metrics``."""
    rc = result.resolved
    cfg = dataclasses.asdict(rc.config)
    sim_time = float(result.data[-1, 0]) if len(result.data) else 0.0
    return {
        "status": result.status,
        "message": result.message,
        "csv": csv_name,
        "rows": int(len(result.data)),
        "config": cfg,
        "controller_fmu": f"{rc.entry.fmu}.fmu",
        "parameters": {
            "plant": flat_dict(rc.plant),
            "controller": flat_dict(rc.controller),
            "reference": {"scenario": rc.config.scenario, **flat_dict(rc.reference)},
        },
        "versions": versions(),
        "timing": {**result.timing, "simulated_s": sim_time,
                   "real_time_factor": sim_time / result.wall_time if result.wall_time > 0 else None},
        "metrics": metrics,
    }


def strict_json(obj: Any) -> Any:
    """Replace non-finite floats (NaN, inf from a diverged run) by None, recursively."""
    if isinstance(obj, float):
        return obj if np.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: strict_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [strict_json(v) for v in obj]
    return obj


def write_run(result, out_dir: Path | str, plot: bool = True, metrics: dict[str, Any] | None = None) -> dict[str, Path]:
    """Write CSV, sidecar JSON and (if possible) the tracking-error plot; returns the paths.

    ``metrics`` are the sidecar's summary metrics, :func:`tracking_metrics` of ``result`` if not given.
    """
    out_dir = Path(out_dir)
    rc = result.resolved.config
    stem = f"{rc.scenario}_{rc.controller}"
    paths = {"csv": out_dir / f"{stem}.csv", "json": out_dir / f"{stem}.json"}
    write_csv(paths["csv"], result.columns, result.data)
    if metrics is None:
        metrics = tracking_metrics(result)
    meta = strict_json(sidecar(result, paths["csv"].name, metrics))
    atomic_write(paths["json"], lambda f: json.dump(meta, f, indent=2, default=str, allow_nan=False))
    if plot and len(result.data) > 1:
        paths["png"] = out_dir / f"{stem}_tracking_error.png"
        plot_tracking_error(result, paths["png"])
    return paths

