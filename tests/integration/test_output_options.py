"""``cable-cosim run --output-interval --variables --format``: the file holds the rows at t = k DT and the last,
the selected columns, as CSV or Parquet with the same values bit for bit, the units in the Parquet schema; the
metrics are those of the full-rate run; bad options are one line before anything is built."""
from __future__ import annotations

import json
import re

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from master.results.csv_file import read_csv
from tests.integration.cli_process import cli

pytestmark = pytest.mark.fmu
THIN = ["--output-interval", "0.03", "--variables", "plant.q", "controller.*", "reference.qd[2]"]


@pytest.fixture(scope="module")
def runs(fmu_dir, tmp_path_factory):
    """The same 0.5 s run of Van's law written three ways into one folder: in full, thinned as CSV and as
    Parquet; the sidecars by the option that differs."""
    out = tmp_path_factory.mktemp("output")
    base = ["run", "--controller", "pid_nftsm", "--stop-time", "0.5", "--fmu-dir", str(fmu_dir), "--out", str(out),
            "--no-plot", "--progress", "off"]
    for extra in ([], THIN, [*THIN, "--format", "parquet"]):
        proc = cli(*base, *extra)
        assert proc.returncode == 0, proc.stderr
        (out / f"stdout{len(extra)}.txt").write_text(proc.stdout)
    sidecars = {}
    for path in out.glob("*.json"):
        meta = json.loads(path.read_text())
        kind = "parquet" if "parquet" in meta else "full" if meta["output"]["output_interval"] is None else "csv"
        sidecars[kind] = meta
    assert set(sidecars) == {"full", "csv", "parquet"}  # three stems: none overwrote another
    return out, sidecars


def _bits(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64).view(np.uint64)


def test_the_printed_times_nest_and_the_real_time_factor_is_that_of_the_simulation(runs):
    out, sidecars = runs
    line = (out / "stdout0.txt").read_text().splitlines()[-1]
    m = re.fullmatch(r"  wall time ([0-9.]+) s \(the simulation ([0-9.]+) s, of which the loop ([0-9.]+) s\), "
                     r"real-time factor ([0-9.]+)x \(simulated over the simulation's wall time\)", line)
    assert m, line
    command, simulation, loop, factor = map(float, m.groups())
    assert command >= simulation >= loop and simulation > 0
    # printed to 2 decimals (the times) and 1 (the factor): the factor of 0.5 s over the unrounded simulation time
    assert 0.5 / (simulation + 0.005) - 0.05 <= factor <= 0.5 / max(simulation - 0.005, 1e-9) + 0.05


def test_the_thinned_files_hold_the_full_runs_rows_at_k_dt_and_the_last_bit_for_bit(runs):
    out, meta = runs
    full = read_csv(out / meta["full"]["csv"])
    rows = sorted(set(range(0, 501, 30)) | {500})  # t = 0, 0.03, ..., 0.48 s and the last row, t = 0.5 s
    columns = ["time", "reference.qd[2]", "plant.q[1]", "plant.q[2]",
               *[c for c in full.columns if c.startswith("controller.")]]
    expected = full.iloc[rows][columns].to_numpy()
    thinned = read_csv(out / meta["csv"]["csv"])
    table = pq.read_table(out / meta["parquet"]["parquet"])
    assert list(thinned.columns) == columns == table.column_names
    assert np.array_equal(_bits(thinned.to_numpy()), _bits(expected))
    assert np.array_equal(_bits(np.column_stack([table[c].to_numpy() for c in columns])), _bits(expected))
    assert thinned["time"].iloc[-1] == 0.5 and thinned["time"].iloc[1] == 0.03
    assert meta["csv"]["rows"] == meta["parquet"]["rows"] == len(rows) == 18


def test_the_parquet_schema_carries_the_units_of_the_fmus(runs, fmu_dir):
    from fmpy import read_model_description

    out, meta = runs
    declared = {"time": "s"}
    for component, fmu in (("plant", "CablePlant"), ("controller", "PidNftsm"), ("reference", "Reference")):
        declared.update({f"{component}.{v.name}": v.unit
                         for v in read_model_description(str(fmu_dir / f"{fmu}.fmu")).modelVariables})
    schema = pq.read_schema(out / meta["parquet"]["parquet"])
    units = json.loads(schema.metadata[b"units"])
    assert units == {c: declared[c] for c in schema.names} == meta["parquet"]["units"]
    assert {f.name: f.metadata[b"unit"].decode() for f in schema} == units
    assert units["controller.singular_term[1]"] == "1" and units["controller.u_bar[2]"] == "rad/s2"


def test_the_metrics_are_those_of_the_full_rate_run(runs):
    _, meta = runs
    assert meta["csv"]["metrics"] == meta["full"]["metrics"] == meta["parquet"]["metrics"]
    assert meta["full"]["metrics"]["singular_gt_10[1]"] is not None
    assert meta["parquet"]["output"] == {"output_interval": 0.03, "variables": THIN[3:], "format": "parquet"}
    assert meta["full"]["output"] == {"output_interval": None, "variables": None, "format": "csv"}


def test_a_parquet_result_reads_back_through_read_result(runs):
    from master import read_result

    out, meta = runs
    df, sidecar = read_result(out / meta["parquet"]["parquet"])
    assert sidecar == meta["parquet"] and len(df) == 18
    pd.testing.assert_frame_equal(df, read_csv(out / meta["csv"]["csv"]))


@pytest.mark.parametrize("args, message", [
    (["--output-interval", "0.0025"], "error: output-interval = 0.0025 is not allowed: must be a whole multiple of "
                                      "the step h = 0.001 s (e.g. 0.01)"),
    (["--variables", "plant.qq"], "error: --variables plant.qq is not allowed: it names no recorded column; did you "
                                  "mean plant.q? "),
    (["--controller", "pid1", "--variables", "controller.k_hat"], "error: --variables controller.k_hat is not "
                                                                  "allowed: it names no recorded column"),
])
def test_bad_output_options_are_one_line_before_anything_is_built(tmp_path, args, message):
    proc = cli("run", "--fmu-dir", str(tmp_path / "fmus"), "--out", str(tmp_path / "out"), *args)
    assert proc.returncode == 2 and proc.stderr.startswith(message) and proc.stderr.count("\n") == 1, proc.stderr
    assert not (tmp_path / "fmus").exists() and not (tmp_path / "out").exists()
