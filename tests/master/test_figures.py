"""The figures of a run and of the comparison, drawn from synthetic tables: files, units, legends, styles."""
from __future__ import annotations

import re

import numpy as np
import pandas as pd
import pytest

from master.config import RunSpec
from master.cosim import RunResult
from master.results import figures
from master.studies.compare import paper_controllers, scenario_figures
from master.studies.compare_report import FIGURES

H = 1e-3
T_END = 3.0  # s: a transient and a steady phase
UNIT = re.compile(r"\[[^\]]+\]")


def _signals(t: np.ndarray, j: int, shift: float) -> dict[str, np.ndarray]:
    qd = np.sin(np.pi * t / 6) + np.sin(np.pi * t / 8)
    e = 0.08 * np.exp(-3 * t) + 1e-3 * (1 + shift) * np.sin(2 * np.pi * t)
    de = 1e-3 * np.sin(2 * np.pi * 50 * t + shift)  # crosses zero every 10 ms
    return {f"reference.qd[{j}]": qd, f"reference.dqd[{j}]": np.cos(t) + de, f"plant.q[{j}]": qd - e,
            f"plant.dq[{j}]": np.cos(t), f"plant.ddq[{j}]": -np.sin(t),
            f"controller.tau[{j}]": 250 * np.exp(-50 * t) + 20 * np.sin(t + shift),
            f"controller.k_hat[{j}]": 1 + 9 * np.exp(-t), f"controller.H_hat[{j}]": np.sin(t + shift),
            f"controller.u_bar[{j}]": 0.1 * np.maximum(np.abs(de), 2.0 ** -52) ** -0.25,
            f"controller.singular_term[{j}]": np.maximum(np.abs(de), 2.0 ** -52) ** -0.25}


def _table(shift: float) -> pd.DataFrame:
    t = np.arange(int(round(T_END / H)) + 1) * H
    return pd.DataFrame({"time": t, **_signals(t, 1, shift), **_signals(t, 2, 2 * shift)})


@pytest.fixture(scope="module")
def frames():
    """The runs' tables as read from their CSVs (DataFrames), with the sidecar's parameters."""
    meta = {"parameters": {"controller": {"M_bar[1]": 0.5, "M_bar[2]": 0.2}}}
    return {(s, c): (_table(0.1 * k), meta) for s in FIGURES for k, c in enumerate(paper_controllers())}


@pytest.fixture(scope="module")
def tables(frames):
    """The same tables as compare keeps them: column name -> numpy array."""
    return {key: ({name: df[name].to_numpy() for name in df.columns}, meta) for key, (df, meta) in frames.items()}


def _check_layout(fig) -> None:
    """Units on every row's y label and on the time axes; the figure legend outside every axis."""
    fig.draw_without_rendering()
    axes = [ax for ax in fig.axes if ax.get_visible()]
    rows: dict[tuple, bool] = {}
    for ax in axes:
        spec = ax.get_subplotspec()
        key = (spec.get_gridspec(), spec.rowspan.start)
        label = ax.get_ylabel()
        assert not label or UNIT.search(label), label
        rows[key] = rows.get(key, False) or bool(label)
        if ax.get_xlabel():
            assert ax.get_xlabel().endswith("[s]"), ax.get_xlabel()
    assert all(rows.values()), "a row of axes without a y label"
    renderer = fig.canvas.get_renderer()
    for legend in fig.legends:
        box = legend.get_window_extent(renderer)
        for ax in axes:
            assert not box.overlaps(ax.get_window_extent(renderer)), "legend over an axis"
    for ax in axes:
        assert ax.get_legend() is None  # no legend inside an axis


def test_style_table_tells_every_controller_apart():
    assert set(figures.styles()) == set(paper_controllers())
    colours = [colour for colour, _, _ in figures.styles().values()]
    styles = [repr(ls) for _, ls, _ in figures.styles().values()]
    assert len(set(colours)) == len(colours) and len(set(styles)) == len(styles)
    assert len({label for _, _, label in figures.styles().values()}) == len(paper_controllers())


def test_run_figure(tmp_path):
    resolved = RunSpec(controller="pid_nftsm", coupling="jacobi", tde_delay_steps=2,
                       overrides={"plant.m2": 1.5, "controller.K_p[1]": 50.0})
    df = _table(0.0)
    result = RunResult(resolved, list(df.columns), df.to_numpy(), "ok", "", 1.0, {})
    fig = figures.tracking_figure(result)
    title = fig.get_suptitle()
    assert "plant.m2 = 1.5" in title and "controller.K_p[1] = 50" in title
    assert "jacobi" in title and "L = 2 steps" in title
    _check_layout(fig)
    # the torque spike at t = 0 lies in the transient panel; the steady panel scales to the steady phase
    tau_steady = fig.axes[7]
    assert tau_steady.get_xlim()[0] == 2.0 and tau_steady.get_ylim()[1] < 50
    path = tmp_path / "run.png"
    figures.plot_tracking_error(result, path)
    assert path.stat().st_size > 10_000 and list(tmp_path.iterdir()) == [path]


def _plotted_with_the_data(result, title):
    """The run figure made the plain way, each line plotted with its data (``Axes.plot``), as a reference."""
    t = result.column("time")
    fig, axes, windows = figures.phase_grid(figures.TrackingFigure.ROWS, float(t[-1]), title, row_height=1.7)
    for i in (1, 2):
        colour, ls = figures.JOINT[i]
        qd, q = result.column(f"reference.qd[{i}]"), result.column(f"plant.q[{i}]")
        figures.plot_windows(axes[i - 1], windows, t, qd, label="reference qd", **figures.REFERENCE)
        figures.plot_windows(axes[i - 1], windows, t, q, color=colour, ls=ls, lw=1.0, zorder=3, label=f"joint {i}")
        with np.errstate(invalid="ignore"):
            e = qd - q
        figures.plot_windows(axes[2], windows, t, e, color=colour, ls=ls, lw=1.0, label=f"joint {i}")
        figures.plot_windows(axes[3], windows, t, result.column(f"controller.tau[{i}]"), color=colour, ls=ls,
                             lw=1.0, label=f"joint {i}")
    figures.legend_below(fig, axes)
    return fig


@pytest.mark.parametrize("end", ["ok", "diverged"])
def test_run_figure_laid_out_ahead_is_the_figure_made_at_once(end):
    """The output process lays the run figure out during the loop, then fills it: the PNG is byte for
    byte that of the figure plotted with its data at once (a diverged run's inf included)."""
    resolved = RunSpec(controller="pid_fontsm", overrides={"plant.m2": 1.5})
    df = _table(0.3)
    if end == "diverged":
        df.loc[df.index[-3:], "plant.q[1]"] = np.inf
    result = RunResult(resolved, list(df.columns), df.to_numpy(), end, "", 1.0, {})
    title = figures.run_title(result)
    ahead = figures.TrackingFigure(T_END, figures.config_title(resolved))  # the title planned for an ok run
    assert ahead.fits(float(df["time"].iloc[-1]), title)
    reference = figures.png_bytes(_plotted_with_the_data(result, title))
    assert figures.png_bytes(ahead.fill(result, title)) == reference
    assert figures.png_bytes(figures.tracking_figure(result, title)) == reference
    assert not ahead.fits(T_END / 2, title)  # a run that stopped early: other windows, a figure made anew
    assert not ahead.fits(T_END, title + "\none more line")


def comparison_figures(tables):
    """``(file name, figure)`` of every comparison figure whose runs are in ``tables``, as compare draws them."""
    for s in FIGURES:
        for name, uses, draw in scenario_figures(s):
            runs = {c: tables[(s, c)] for c in paper_controllers() if c in uses and (s, c) in tables}
            if runs:
                yield name, draw(runs)


def test_comparison_figures(tables):
    names = []
    for name, fig in comparison_figures(tables):
        names.append(name)
        _check_layout(fig)
        if "k_hat" in name:  # each law's gain with its own unit (rad/s2 proposed, rad/s Van)
            labels = {ax.get_ylabel() for ax in fig.axes}
            assert "joint 1: k_hat [rad/s²]" in labels and "joint 1: k_hat [rad/s]" in labels
        if "tde_error" in name:  # the proposed law drawn on top
            for ax in fig.axes:
                lines = {line.get_label(): line.get_zorder() for line in ax.get_lines()}
                top = figures.styles()["pid_fontsm"][2]
                assert lines[top] == max(lines.values())
        if "tracking_error" in name or "control" in name:  # five controllers, each in its own style
            styles = {(line.get_color(), repr(line.get_linestyle())) for line in fig.axes[0].get_lines()}
            assert len(styles) == len(paper_controllers())
        if name.endswith("_zoom.png"):  # de, u_bar and the singular element each on its own axis
            ylabels = [ax.get_ylabel() for ax in fig.axes[::2]]
            assert [label.split(" [")[0] for label in ylabels][:2] == ["de", "u_bar"]
            for ax in fig.axes:
                t0, t1 = ax.get_xlim()
                assert t1 - t0 < 0.1
                guides = [line for line in ax.get_lines() if line.get_xdata()[0] == line.get_xdata()[-1]]
                assert len(guides) >= 5  # the zero crossings of de, 10 ms apart
    assert len(names) == sum(len(nums) for nums in FIGURES.values())
    for s, nums in FIGURES.items():
        for num in nums:
            assert sum(n.startswith(f"fig{num:02d}_{s}_") for n in names) == 1, num


def test_comparison_figures_are_the_same_from_columns_and_from_dataframes(tables, frames):
    from_columns = [(name, figures.png_bytes(fig)) for name, fig in comparison_figures(tables)]
    from_frames = [(name, figures.png_bytes(fig)) for name, fig in comparison_figures(frames)]
    assert [name for name, _ in from_columns] == [name for name, _ in from_frames]
    for (name, png), (_, expected) in zip(from_columns, from_frames):
        assert png == expected, name


def test_output_units_come_from_the_law_specs():
    assert figures.output_unit("pid_fontsm", "k_hat") == "rad/s²"
    assert figures.output_unit("pid_nftsm", "k_hat") == "rad/s"
    assert figures.output_unit("pid_fontsm", "tau") == "N·m"


def test_figure_table_reads_a_long_run_in_bounded_memory_and_keeps_every_peak(tmp_path):
    """A run longer than FIGURE_ROWS is reduced to at most FIGURE_ROWS rows of the figure's columns, and the
    minimum and maximum of every drawn series over each bucket survive (a one-sample spike included)."""
    import dataclasses

    import numpy as np

    from master.results.files import figure_table, write_csv
    from master.results.output import FIGURE_COLUMNS

    @dataclasses.dataclass
    class Table:
        columns: list
        data: np.ndarray
        n_rows: int

    n = 100_001
    t = np.arange(n) * 1e-3
    cols = ["time", "plant.dq[1]"] + list(FIGURE_COLUMNS[1:])
    data = np.column_stack([t, np.cos(t)] + [np.sin(t * (j + 1)) for j in range(len(FIGURE_COLUMNS) - 1)])
    data[54_321, cols.index("controller.tau[2]")] = 250.0  # a one-sample spike
    path = tmp_path / "run.csv"
    write_csv(path, cols, data)
    small = figure_table(Table(cols, data, n), path, max_rows=n)
    assert small.columns == list(FIGURE_COLUMNS) and np.array_equal(small.data, data[:, [cols.index(c) for c in
                                                                                      FIGURE_COLUMNS]])
    reduced = figure_table(Table(cols, data, n), path, max_rows=5_000)
    assert reduced.columns == list(FIGURE_COLUMNS)
    assert len(reduced.data) <= 5_000 + 13
    assert np.all(np.diff(reduced.data[:, 0]) > 0)  # rows in time order, none twice
    tau2 = reduced.data[:, FIGURE_COLUMNS.index("controller.tau[2]")]
    assert tau2.max() == 250.0 and reduced.data[tau2.argmax(), 0] == t[54_321]
    for j, c in enumerate(FIGURE_COLUMNS[1:], start=1):
        full = data[:, cols.index(c)]
        assert reduced.data[:, j].max() == full.max() and reduced.data[:, j].min() == full.min()
