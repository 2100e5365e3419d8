"""The output beside the loop: the CSV and figure child process, the figure rows, the figure tasks of compare."""
from __future__ import annotations

import dataclasses
import os
import signal
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from master.results.files import CsvSink, figure_table, write_csv
from master.results.output import FIGURE_COLUMNS, FigureRows, OutputProcess
from master.studies.compare import FigureTasks, paper_controllers, scenario_figures
from master.studies.compare_report import FIGURES

COLUMNS = ["time", "reference.qd[1]", "reference.qd[2]", "plant.q[1]", "plant.dq[1]", "plant.q[2]",
           "controller.tau[1]", "controller.tau[2]", "controller.k_hat[1]"]


def table(n: int, seed: int = 3) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 1e-3
    data = np.column_stack([t] + [np.sin(t * (j + 1)) + 1e-3 * rng.normal(size=n) for j in range(len(COLUMNS) - 1)])
    data[n // 3, COLUMNS.index("controller.tau[1]")] = 300.0  # a one-sample spike
    data[5, 3] = -0.0
    return data


def stream(sink: CsvSink, data: np.ndarray, block: int = 1000) -> None:
    sink.open(COLUMNS)
    for k0 in range(0, len(data), block):
        sink.write(data[k0:k0 + block])
    sink.close("ok")


def test_the_output_process_writes_the_csv_of_the_sink_and_its_figure(tmp_path):
    data = table(4321)
    here = CsvSink(tmp_path / "here.csv")
    stream(here, data)
    with OutputProcess(figure=True) as output:
        sink = CsvSink(tmp_path / "child.csv", output, planned_rows=len(data))
        stream(sink, data)
        assert (tmp_path / "child.csv").read_bytes() == (tmp_path / "here.csv").read_bytes()
        assert sink.metrics() == here.metrics() and sink.rows == len(data)
        output.draw(tmp_path / "run.png", "a title")
        assert output.wait_drawn() > 0.0
    with Image.open(tmp_path / "run.png") as png:
        assert png.size[0] > 1000 and png.size[1] > 500
    assert sorted(p.name for p in tmp_path.iterdir()) == ["child.csv", "here.csv", "run.png"]


@pytest.mark.parametrize("rows", [4001, 2500], ids=["as planned", "stopped early"])
def test_the_figure_laid_out_ahead_is_the_figure_of_the_rows(tmp_path, rows):
    """Told the planned run (4 s), the process lays the figure out during the loop: a run that ends as
    planned fills it, one that stops early gets it made anew; both PNGs are those made from the rows."""
    from master.results import figures
    from master.results.output import Columns

    data = table(rows)
    with OutputProcess(figure=True) as output:
        output.expect_figure((4.0, "a title"))
        stream(CsvSink(tmp_path / "child.csv", output, planned_rows=4001), data)
        output.draw(tmp_path / "run.png", "a title")
        output.wait_drawn()
    made = figures.png_bytes(figures.tracking_figure(Columns(list(FIGURE_COLUMNS), data[:, [COLUMNS.index(c) for c in
                                                                                          FIGURE_COLUMNS]]),
                                                     "a title"))
    assert (tmp_path / "run.png").read_bytes() == made


def test_an_error_in_the_output_process_is_raised_by_the_call_that_waits_for_it(tmp_path):
    with OutputProcess(figure=False) as output:
        sink = CsvSink(tmp_path / "no such folder" / "rows.csv", output, planned_rows=10)
        with pytest.raises(FileNotFoundError, match="no such folder"):
            stream(sink, table(10))
    with OutputProcess(figure=False) as output:
        sink = CsvSink(tmp_path / "rows.csv", output, planned_rows=3000)
        sink.open(COLUMNS)
        sink.write(table(1000))
        os.kill(output._proc.pid, signal.SIGKILL)
        output._proc.join()
        with pytest.raises(OSError, match=r"the process writing the CSV and the figure \(pid \d+\) ended early"):
            for _ in range(3):  # the pipe may still take a block
                sink.write(table(1000))
            sink.close("ok")


def test_the_output_process_ignores_sigint_and_ends_when_its_parent_closes_the_pipe(tmp_path):
    with OutputProcess(figure=False) as output:
        stream(CsvSink(tmp_path / "one.csv", output, planned_rows=10), table(10))  # the child is set up
        os.kill(output._proc.pid, signal.SIGINT)
        stream(CsvSink(tmp_path / "two.csv", output, planned_rows=10), table(10))
        assert output._proc.is_alive()
    assert output._proc.exitcode == 0
    assert (tmp_path / "two.csv").read_bytes() == (tmp_path / "one.csv").read_bytes()


@dataclasses.dataclass
class Run:
    n_rows: int


@pytest.mark.parametrize("n, max_rows, block", [(4321, 5000, 1000), (100_001, 5_000, 1000), (100_001, 5_000, 777),
                                                (20_001, 1_000, 1)])
def test_figure_rows_block_by_block_are_the_rows_figure_table_reads_back(tmp_path, n, max_rows, block):
    data = table(n)
    write_csv(tmp_path / "run.csv", COLUMNS, data)
    rows = FigureRows(COLUMNS, n, max_rows)
    for k0 in range(0, n, block):
        rows.add(data[k0:k0 + block])
    kept, back = rows.table(), figure_table(Run(n), tmp_path / "run.csv", max_rows)
    assert kept.columns == back.columns == list(FIGURE_COLUMNS)
    assert np.array_equal(kept.data, back.data)
    assert len(kept.data) <= max_rows + 2 * len(FIGURE_COLUMNS)
    full = data[:, [COLUMNS.index(c) for c in FIGURE_COLUMNS]]
    assert np.array_equal(kept.data, full) == (n <= max_rows)
    for j in range(1, len(FIGURE_COLUMNS)):  # every peak survives
        assert kept.data[:, j].max() == full[:, j].max() and kept.data[:, j].min() == full[:, j].min()


class Client:
    """What FigureTasks asks of a Dask client, recorded."""

    def __init__(self) -> None:
        self.submitted: list[tuple[str, list[str]]] = []

    def scatter(self, data, hash=True):
        return ("scattered", data)

    def submit(self, func, s, index, runs, priority=0, key=None):
        assert priority > 0 and key.startswith(f"figure-{scenario_figures(s)[index][0]}-")
        assert all(value == ("scattered", (s, c)) for c, value in runs.items())
        self.submitted.append((scenario_figures(s)[index][0], list(runs)))


def test_each_comparison_figure_is_submitted_once_all_the_runs_it_draws_have_finished():
    client = Client()
    tasks = FigureTasks(client, ("sine", "triangle"), paper_controllers(), Path("out"))
    tasks.finished("sine", "pid_nftsm", ("sine", "pid_nftsm"))
    assert client.submitted == [("fig08_sine_van_singular.png", ["pid_nftsm"]),
                                ("fig09_sine_van_singular_zoom.png", ["pid_nftsm"])]
    tasks.finished("sine", "pid_fontsm", ("sine", "pid_fontsm"))
    assert client.submitted[2:] == [("fig06_sine_k_hat.png", ["pid_fontsm", "pid_nftsm"])]
    tasks.finished("sine", "tde_smc", None)  # a run that gave no table: drawn without it
    assert client.submitted[3:] == [("fig07_sine_tde_error.png", ["pid_fontsm", "pid_nftsm"])]
    tasks.finished("triangle", "pid1", ("triangle", "pid1"))
    tasks.finished("sine", "pid1", ("sine", "pid1"))
    assert len(client.submitted) == 4
    tasks.finished("sine", "pid2", ("sine", "pid2"))
    assert [name for name, _ in client.submitted[4:]] == ["fig03_sine_tracking.png", "fig04_sine_tracking_error.png",
                                                          "fig05_sine_control.png"]
    assert client.submitted[4][1] == ["pid_fontsm", "pid_nftsm", "pid1", "pid2"]
    for c in ("pid2", "tde_smc", "pid_fontsm", "pid_nftsm"):
        tasks.finished("triangle", c, ("triangle", c))
    names = [name for name, _ in client.submitted]
    assert sorted(names) == sorted(name for s in FIGURES for name, _, _ in scenario_figures(s))
    assert not tasks.todo
