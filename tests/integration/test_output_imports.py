"""No figure, no matplotlib: runs, compare and studies without figures never import it, in the client or a worker.

Each case runs in a process of its own (``sys.modules`` of the test process says nothing); the Dask
cases on a LocalCluster of one worker process, whose modules are listed after the work.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from master.config import RunSpec
from master.results.csv_file import read_csv
from master.studies.compare import metrics_rows, write_metrics
from master.studies.compare_report import write_report

pytestmark = pytest.mark.fmu

ROOT = Path(__file__).resolve().parents[2]

SCRIPT = r"""
import json, sys
from pathlib import Path

case, fmu_dir, out = sys.argv[1:4]


def matplotlib_modules():
    return sorted(m for m in sys.modules if m.partition(".")[0] in ("matplotlib", "PIL"))


report = {}
if case in ("cli", "cli-figure"):
    from master.cli import main
    report["rc"] = main(["run", "--fmu-dir", fmu_dir, "--out", out, "--stop-time", "0.5", "--progress", "off"]
                        + (["--no-plot"] if case == "cli" else []))
elif case == "api":
    from master.config import RunSpec
    from master.cosim import run
    from master.results.files import write_run
    result = run(RunSpec(stop_time=0.5), fmu_dir, progress=False)
    write_run(result, out, plot=False)
    report["rc"] = 0 if result.ok else 1
else:
    from dask.distributed import Client, LocalCluster
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=":0") as cluster, \
            Client(cluster) as client:
        if case == "compare":
            from master.studies.compare import compare
            report["summary"] = compare(out_dir=out, stop_time=2.1, fmu_dir=fmu_dir, figures=False, log=None,
                                        client=client)
        else:
            from master.studies.study import run_study
            study = Path(out) / "study.toml"
            study.write_text('controllers = ["pid_fontsm", "pid1"]\nscenarios = ["sine"]\nstop_time = 0.05\n'
                             'step = 1e-3\nsave_series = true\n[grid]\ntde_delay_steps = [1, 2]\n')
            report["runs"] = len(run_study(study, client=client, fmu_dir=fmu_dir))
        report["worker"] = list(client.run(matplotlib_modules).values())[0]
report["client"] = matplotlib_modules()
print(json.dumps(report))
from master.fmi import hard_exit
hard_exit(0)
"""


def modules_after(case: str, fmu_dir: Path, out: Path) -> dict:
    out.mkdir(exist_ok=True)
    proc = subprocess.run([sys.executable, "-c", SCRIPT, case, str(fmu_dir), str(out)], capture_output=True,
                          text=True, timeout=300, env=dict(os.environ, PYTHONPATH=str(ROOT)), cwd=out)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("case", ["cli", "api"])
def test_a_run_without_its_figure_imports_no_matplotlib(fmu_dir, tmp_path, case):
    report = modules_after(case, fmu_dir, tmp_path)
    assert report["rc"] == 0 and report["client"] == []
    assert sorted(p.suffix for p in tmp_path.glob("sine_pid_fontsm*")) == [".csv", ".json"]


def test_a_run_draws_its_figure_in_the_output_process_only(fmu_dir, tmp_path):
    """The command's own process never imports matplotlib: the output process draws the figure."""
    report = modules_after("cli-figure", fmu_dir, tmp_path)
    assert report["rc"] == 0 and report["client"] == []
    assert sorted(p.suffix for p in tmp_path.glob("sine_pid_fontsm*")) == [".csv", ".json", ".png"]


def test_a_study_imports_no_matplotlib_in_its_workers_or_without_its_report(fmu_dir, tmp_path):
    report = modules_after("study", fmu_dir, tmp_path)
    assert report["runs"] == 4 and report["worker"] == [] and report["client"] == []


def test_compare_without_figures_imports_no_matplotlib_and_reports_what_its_csvs_hold(fmu_dir, tmp_path):
    """Its metrics and report come from the runs' tables in memory: the same, to the byte, as from the CSVs."""
    report = modules_after("compare", fmu_dir, tmp_path)
    assert report["worker"] == [] and report["client"] == []
    summary = report["summary"]
    assert summary["figures"] == [] and not list(tmp_path.glob("*.png"))
    tables = {(r["scenario"], r["controller"]): (read_csv(r["csv"]), json.loads(Path(r["json"]).read_text()))
              for r in summary["results"]}
    assert len(tables) == 10
    again = tmp_path / "again"
    again.mkdir()
    rows = metrics_rows(tables)
    write_metrics(rows, again)
    write_report(rows, tables, again, RunSpec(stop_time=2.1), summary["wall_s"], summary["jobs"], drawn=False,
                 planned={s: [c for (sc, c) in tables if sc == s] for s in ("sine", "triangle")})
    for name in ("REPORT.md", "metrics.csv", "metrics.md"):
        assert (again / name).read_text() == (tmp_path / name).read_text(), name
