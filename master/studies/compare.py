"""``cable-cosim compare``: the paper's comparison (section 4) through the FMUs.

Runs the five controllers on both simulations as a study on Dask, and
writes into the output folder:

- ``<scenario>_<controller>.csv`` (+ ``.json`` sidecar) for every run;
- ``metrics.csv`` and ``metrics.md``: the metrics of :mod:`master.results.metrics` per
  scenario, controller and joint;
- the figures that correspond to the paper's Figures 3-16 (``fig03_...png``), drawn by tasks
  on the same Dask cluster as the runs they draw finish;
- ``REPORT.md``: the paper's claims of section 4.2, one by one, against what
  this simulation shows (:mod:`master.studies.compare_report`: verdicts computed from the
  metrics, with numbers, each naming its figure).
"""
from __future__ import annotations

import json
import os
import time
import uuid
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ..config import RunSpec
from ..errors import ConfigError
from ..registry import controllers as registered
from ..registry import get_controller
from ..results import figures
from ..results.files import atomic_write, run_table, versions, write_run, writing
from ..results.metrics import METRIC_COLUMNS, STEADY_FROM, metrics_of, run_metrics
from ..results.selection import OutputSelection
from ..results.space import Need, check_space, is_no_space, no_space
from ..results.units import column_units, missing_signal_fmus, table_units, write_units
from .compare_report import FIGURES, figure_names, markdown_table, write_report
from .engine import PlannedRun

Table = Mapping[str, np.ndarray]  # a run's columns by name (a dict of arrays or a DataFrame)
Run = tuple[Table, Mapping[str, Any]]  # (its table, its sidecar)

SCENARIOS_ORDER = ("sine", "triangle")


def paper_controllers() -> tuple[str, ...]:
    """The paper's controllers, in table order: the built-in ones (a plugin's joins through ``controllers``)."""
    return tuple(name for name, spec in registered().items() if spec.law.__module__.startswith("controller_fmu."))


def compare(out_dir: Path | str = "results/compare", stop_time: float = 20.0, step: float = 1e-3,
            tde_delay_steps: int = 1, coupling: str = "gauss-seidel", fmu_dir: str = "fmus",
            controllers: Iterable[str] | None = None, scenarios: Iterable[str] = SCENARIOS_ORDER,
            jobs: int | None = None, figures: bool = True, log: Callable[[str], None] | None = print,
            client: Any = None, force: bool = False,
            output: OutputSelection | None = None, fmi_version: int = 2) -> dict[str, Any]:
    """Run every (scenario, controller) as a study on Dask (:mod:`master.studies.engine`), then analyse the runs.

    ``jobs`` local worker processes run the 10 runs (or ``client``'s cluster); each run's data file and
    sidecar are the files of ``cable-cosim run``, written atomically as the run finishes; ``output``: the
    rows, columns and format those files keep (:class:`master.results.selection.OutputSelection`; a name
    of ``variables`` must select a column of at least one run). Metrics, figures and report are those of
    the full-rate runs, whatever the files keep. ``force``: replace another comparison's results in
    ``out_dir`` (:func:`claim_folder`). ``fmi_version``: the FMUs that run, FMI 2.0 (those of ``fmu_dir``) or
    FMI 3.0 (those of its subfolder ``fmi3``, through fmpy's FMI 3.0 API), built there if missing or stale. With
    ``figures`` each figure is a task on the same cluster, submitted as soon as the runs it draws
    are done (:class:`FigureTasks`); metrics and report come from the runs' tables meanwhile.
    """
    from ..builder.fmus import build_all
    from ..builder.layout import fmu_folder
    from ..results.csv_file import csv_writer
    from .engine import execute, open_client

    csv_writer()  # the runs' CSVs can be written: told before any run
    controllers = tuple(controllers or paper_controllers())
    planned = run_specs(stop_time, step, tde_delay_steps, coupling, controllers, scenarios, fmi_version)
    folder = fmu_folder(fmu_dir, fmi_version)  # the FMUs of the runs' FMI version
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    if jobs is not None and (isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1):
        raise ConfigError(f"jobs = {jobs!r} is not allowed: must be an integer >= 1")
    jobs = jobs or max(1, min(len(planned), os.cpu_count() or 1))
    output = output or OutputSelection()
    check_selection(output, planned)
    configuration = {"runs": [p.spec.to_dict() for p in planned], "output": output.to_dict()}
    claim_folder(out_dir, configuration, force)
    need = results_need(planned, output, figures)
    check_space(out_dir, need, "nothing was run")
    t0 = time.perf_counter()
    runs: list[dict] = []
    tables: dict[tuple[str, str], tuple[dict[str, np.ndarray], dict]] = {}  # (scenario, controller) -> (table, sidecar)
    drawing: FigureTasks | None = None

    def on_done(run: PlannedRun, outcome: dict[str, Any]) -> None:
        row, result = outcome["row"], outcome["result"]
        stem = f"{run.spec.scenario}_{run.spec.controller}"
        r = {"controller": run.spec.controller, "scenario": run.spec.scenario, "wall_s": row["wall_s"],
             "csv": None, "json": None, "status": row["status"], "message": row["message"], "rows": 0}
        if result is not None:
            paths = write_run(result, out_dir, plot=False, metrics=metrics_of(result), stem=stem,
                              units=column_units(result.columns, folder, run.spec), selection=output)
            r.update(csv=str(paths[output.format]), json=str(paths["json"]), rows=len(result.data))
            if len(result.data):
                tables[(r["scenario"], r["controller"])] = (run_table(result), json.loads(paths["json"].read_text()))
        else:
            for stale in (out_dir / f"{stem}.csv", out_dir / f"{stem}.parquet", out_dir / f"{stem}.json"):
                stale.unlink(missing_ok=True)
        runs.append(r)
        if drawing is not None:
            drawing.finished(r["scenario"], r["controller"], tables.get((r["scenario"], r["controller"])))
        if log:
            log(f"  [{len(runs):2d}/{len(planned)}] {r['scenario']:8s} {r['controller']:10s} {r['status']:8s} "
                f"{r['wall_s'] or 0.0:6.1f} s  ({time.perf_counter() - t0:6.1f} s elapsed)"
                + (f"  {r['message']}" if r["status"] != "ok" else ""))

    try:
        # the cluster first: its workers start while the FMUs are checked (and built if stale)
        with open_client(client, workers=jobs, dashboard=False) as (c, _):  # nobody looks at a 10 s job's dashboard
            build_all(folder, names=["CablePlant", *dict.fromkeys(get_controller(name).fmu for name in controllers),
                                     *missing_signal_fmus(folder)], log=(lambda m: log(m)) if log else None,
                      fmi_version=fmi_version)
            if figures:
                drawing = FigureTasks(c, scenarios, controllers, out_dir)
            execute(planned, c, fmu_dir, True, on_done)
            wall = time.perf_counter() - t0
            rows = metrics_rows(tables)
            write_metrics(rows, out_dir)
            report = write_report(rows, tables, out_dir, planned[0].spec, wall, jobs, drawn=figures,
                                  planned={s: [p.spec.controller for p in planned if p.spec.scenario == s]
                                           for s in scenarios})
            fig_paths = drawing.write() if drawing is not None else []
        summary = {**configuration, "fmi_version": fmi_version, "versions": versions(),
                   "results": sorted(runs, key=lambda r: (r["scenario"], r["controller"])), "wall_s": wall,
                   "jobs": jobs, "figures": [str(p) for p in fig_paths], "report": str(report)}
        atomic_write(out_dir / "compare.json", lambda f: json.dump(summary, f, indent=2))
    except OSError as exc:  # every file is written whole, then renamed into place
        if is_no_space(exc):
            raise no_space(out_dir, need, f"the files of the {len(runs)} run(s) written before are complete, no "
                                          "file is half written and the others are as they were") from None
        raise
    return summary


FIGURE_BYTES = 400_000  # a comparison figure's PNG, at most
SIDECAR_BYTES = 20_000  # a run's JSON sidecar, at most


def results_need(planned: list[PlannedRun], output: OutputSelection, figures: bool) -> Need:
    """The space a comparison's files need: each run's data file and sidecar, the figures, the metrics and report."""
    from ..cosim import columns

    needs = []
    for p in planned:
        plan = output.plan(columns(p.spec), p.spec.step, strict=False)
        needs.append(Need(plan.rows_written(p.spec.n_steps() + 1), len(plan.columns(columns(p.spec))),
                          output.format, extra=SIDECAR_BYTES))
    shown = sum(len(scenario_figures(s)) for s in {p.spec.scenario for p in planned}) if figures else 0
    return Need.total(needs, extra=shown * FIGURE_BYTES + 200_000)


def run_specs(stop_time: float = 20.0, step: float = 1e-3, tde_delay_steps: int = 1, coupling: str = "gauss-seidel",
              controllers: Iterable[str] | None = None, scenarios: Iterable[str] = SCENARIOS_ORDER,
              fmi_version: int = 2) -> list[PlannedRun]:
    """The runs of a comparison, scenario by scenario; the controllers that most figures draw start first
    (:func:`run_order`), so that the figures start early."""
    chosen = tuple(controllers or paper_controllers())
    return [PlannedRun(RunSpec(controller=c, scenario=s, stop_time=stop_time, step=step,
                               tde_delay_steps=tde_delay_steps, coupling=coupling, fmi_version=fmi_version))
            for s in scenarios for c in run_order(chosen, s)]


def check_selection(output: OutputSelection, planned: list[PlannedRun]) -> None:
    """ConfigError (one line) for an output selection that does not fit the runs: an interval that is not a
    multiple of the step, a variable that selects no column of any run."""
    from ..cosim import columns

    if planned:
        output.stride(planned[0].spec.step)
    output.keep(list(dict.fromkeys(c for p in planned for c in columns(p.spec))))


def claim_folder(out_dir: Path, configuration: dict[str, Any], force: bool) -> None:
    """Refuse an ``out_dir`` that holds another comparison's results (its compare.json: other runs or another
    output selection) unless ``force``."""
    previous = out_dir / "compare.json"
    try:
        data = json.loads(previous.read_text())
        held: Any = {"runs": data.get("runs"), "output": data.get("output", OutputSelection().to_dict())}
        if held["runs"] is None:
            held = None
    except (OSError, ValueError, AttributeError):
        held = None if not previous.exists() else "unreadable"
    if held is not None and held != configuration and not force:
        raise ConfigError(f"--out {out_dir} holds the results of another comparison (its compare.json): choose "
                          "another folder, or pass --force to replace them")


# -------------------------------------------------------------------- metrics
def metrics_rows(tables: Mapping[tuple[str, str], Run]) -> list[dict[str, Any]]:
    rows = []
    for s in SCENARIOS_ORDER:
        for c in registered():
            if (s, c) not in tables:
                continue
            table, meta = tables[(s, c)]
            for joint, m in run_metrics(table, meta["parameters"]["controller"]).items():
                rows.append({"scenario": s, "controller": c, "joint": joint, **{k: m.get(k) for k in METRIC_COLUMNS}})
    return rows


def write_metrics(rows: list[dict[str, Any]], out_dir: Path) -> None:
    """``metrics.csv`` (with its units in ``metrics.units.json``) and ``metrics.md``."""
    cols = ["scenario", "controller", "joint", *METRIC_COLUMNS]
    order = list(registered())

    def csv_writer(f: Any) -> None:
        f.write(",".join(cols) + "\n")
        for r in rows:
            f.write(",".join("" if r[c] is None else (repr(r[c]) if isinstance(r[c], float) else str(r[c]))
                             for c in cols) + "\n")
    atomic_write(out_dir / "metrics.csv", csv_writer)
    write_units(out_dir / "metrics.csv", table_units(cols, sorted({r["controller"] for r in rows}, key=order.index)))
    atomic_write(out_dir / "metrics.md", lambda f: f.write(markdown_table(rows)))


# -------------------------------------------------------------------- figures
def with_output(name: str) -> tuple[str, ...]:
    """The registered controllers whose law outputs ``name`` (``k_hat``: the adaptive laws, ``H_hat``: the TDE laws)."""
    return tuple(c for c, spec in registered().items() if any(base == name for base, _, _ in spec.law.OUTPUTS))


def run_order(controllers: Iterable[str], s: str) -> list[str]:
    """``controllers`` by the number of the figures of scenario ``s`` that draw them (most first), then table order."""
    uses = [u for _, u, _ in scenario_figures(s)]
    position = list(registered())
    return sorted(controllers, key=lambda c: (-sum(c in u for u in uses), position.index(c)))


def scenario_figures(s: str) -> list[tuple[str, tuple[str, ...], Callable[..., Any]]]:
    """The paper's figures of scenario ``s``: ``(file name, controllers it draws, draw(runs) -> figure)``.

    ``runs``: {controller: (table, meta)} of the runs of those controllers that gave a table, in
    table order; a figure is drawn when at least one of them did.
    """
    f_track, f_err, f_tau, f_khat, f_tde, f_van, f_zoom = FIGURES[s]
    n_track, n_err, n_tau, n_khat, n_tde, n_van, n_zoom = figure_names(s)
    every = tuple(registered())
    ref = f"{'sinusoidal' if s == 'sine' else 'triangular wave'} reference"
    return [
        (n_track, every, lambda runs: _per_joint(
            runs, f"Fig. {f_track}: trajectory tracking, {ref}", "q [rad]",
            lambda table, meta, j: table[f"plant.q[{j}]"], ref=True, zoom=0.15)),
        (n_err, every, lambda runs: _per_joint(
            runs, f"Fig. {f_err}: tracking error, {ref}", "e = qd - q [rad]",
            lambda table, meta, j: table[f"reference.qd[{j}]"] - table[f"plant.q[{j}]"])),
        (n_tau, every, lambda runs: _per_joint(
            runs, f"Fig. {f_tau}: control effort, {ref}", "τ [N·m]",
            lambda table, meta, j: table[f"controller.tau[{j}]"], zoom=0.25)),
        (n_khat, with_output("k_hat"), lambda runs: _k_hat(
            runs, list(runs), f"Fig. {f_khat}: adaptive gain k_hat, {ref}")),
        (n_tde, with_output("H_hat"), lambda runs: _per_joint(
            runs, f"Fig. {f_tde}: TDE error H - H_hat, {ref}", "H - H_hat [N·m]", _tde_error, zoom=0.1)),
        (n_van, ("pid_nftsm",), lambda runs: _van(
            runs["pid_nftsm"][0], f"Fig. {f_van}: Van's control, {ref}: de, u_bar and the singular element")),
        (n_zoom, ("pid_nftsm",), lambda runs: _van_zoom(
            runs["pid_nftsm"][0], f"Fig. {f_zoom}: Van's control, {ref}, zoom: u_bar and the singular "
                                        "element spike where de crosses zero")),
    ]


def figure_png(s: str, index: int, runs: Mapping[str, Run]) -> bytes:
    """Figure ``index`` of :func:`scenario_figures` of ``s`` from ``runs``, as PNG bytes (a Dask task)."""
    _, _, draw = scenario_figures(s)[index]
    return figures.png_bytes(draw(runs))


class FigureTasks:
    """The figures of a comparison as Dask tasks, each submitted as soon as the runs it draws have finished.

    ``finished(s, c, table)`` records a run (``table`` None if it gave none) and submits the figures
    whose runs have all finished, at a higher priority than the runs still queued, with their tables
    scattered once to the cluster; ``write()`` writes the PNGs into ``out_dir`` as they come and
    returns their paths in the order of the scenarios and of :func:`scenario_figures`.
    """

    def __init__(self, client: Any, scenarios: Iterable[str], controllers: Iterable[str], out_dir: Path) -> None:
        self.client, self.out_dir = client, out_dir
        self.todo = [(s, i, name, tuple(c for c in uses if c in controllers))
                     for s in FIGURES if s in scenarios for i, (name, uses, _) in enumerate(scenario_figures(s))]
        self.done: set[tuple[str, str]] = set()
        self.tables: dict[tuple[str, str], Any] = {}  # (scenario, controller) -> the scattered (table, meta)
        self.futures: dict[str, Any] = {}  # file name -> its task

    def finished(self, s: str, c: str, table: Run | None) -> None:
        self.done.add((s, c))
        if table is not None:
            self.tables[(s, c)] = self.client.scatter(table, hash=False)
        for job in [job for job in self.todo if all((job[0], c) in self.done for c in job[3])]:
            self.todo.remove(job)
            s, index, name, uses = job
            runs = {c: self.tables[(s, c)] for c in uses if (s, c) in self.tables}
            if runs:
                self.futures[name] = self.client.submit(figure_png, s, index, runs, priority=1,
                                                        key=f"figure-{name}-{uuid.uuid4().hex[:8]}")

    def write(self) -> list[Path]:
        from dask.distributed import as_completed

        names = {fut.key: name for name, fut in self.futures.items()}
        for fut in as_completed(list(self.futures.values())):
            png = fut.result()
            atomic_write(self.out_dir / names[fut.key], writing(png), binary=True)
        order = [name for s in FIGURES for name, _, _ in scenario_figures(s)]
        return [self.out_dir / name for name in sorted(self.futures, key=order.index)]


def _tde_error(table: Table, meta: Mapping[str, Any], j: int) -> np.ndarray:
    """The TDE error H - H_hat of joint j: H = tau - M_bar ddq by eq. (4), H_hat by eq. (15)."""
    m_bar = meta["parameters"]["controller"][f"M_bar[{j}]"]
    return table[f"controller.tau[{j}]"] - m_bar * table[f"plant.ddq[{j}]"] - table[f"controller.H_hat[{j}]"]


def _per_joint(runs: Mapping[str, Run], title: str, ylabel: str,
               series: Callable[[Table, Mapping[str, Any], int], np.ndarray], ref: bool = False,
               zoom: float = 0.0) -> Any:
    """``series(table, meta, j)`` of every run, one row per joint, transient and steady phase side by side.

    ``runs``: {controller: (table, meta)}. With ``ref`` the reference qd is drawn too. With ``zoom`` > 0
    a third column shows the steady phase over +-``zoom`` s around the time where the lines part most
    (largest spread between the runs, both joints weighed alike), shaded in the steady-phase panel.
    """
    table0 = next(iter(runs.values()))[0]
    t = np.asarray(table0["time"])
    ys = {j: {c: np.asarray(series(table, meta, j), dtype=float) for c, (table, meta) in runs.items()} for j in (1, 2)}
    windows_zoom = []
    n = min(len(y) for y in ys[1].values())  # a diverged run is shorter
    steady = np.flatnonzero(t[:n] > STEADY_FROM)
    if zoom and steady.size:
        spread = sum(sp / (sp.max() or 1.0) for sp in
                     (np.ptp(np.array([y[:n] for y in ys[j].values()])[:, steady], axis=0) for j in (1, 2)))
        tc = t[steady[np.argmax(spread)]]
        windows_zoom = [(max(STEADY_FROM, tc - zoom), min(t[-1], tc + zoom), "")]
    fig, axes, windows = figures.phase_grid(
        [f"joint {j}: {ylabel}" for j in (1, 2)], float(t[-1]), title,
        extra=(f"zoom at t = {windows_zoom[0][0]:.2f}-{windows_zoom[0][1]:.2f} s",) if windows_zoom else (),
        row_height=2.6)
    for j, row in zip((1, 2), axes):
        lines = [(t, np.asarray(table0[f"reference.qd[{j}]"]), {"label": "reference qd", **figures.REFERENCE})] \
            if ref else []
        lines += [(np.asarray(runs[c][0]["time"]), y, figures.line_kw(c)) for c, y in ys[j].items()]
        for t_c, y, kw in lines:
            figures.plot_windows(row, windows + windows_zoom, t_c, y, **kw)
        if windows_zoom:
            row[-1].set_xlim(windows_zoom[0][0], windows_zoom[0][1])
            row[1].axvspan(windows_zoom[0][0], windows_zoom[0][1], color="0.85", zorder=0)
    figures.legend_below(fig, axes)
    return fig


def _k_hat(runs: Mapping[str, Run], adaptive: list[str], title: str) -> Any:
    """k_hat of the adaptive laws, one column per law (their gains have different units), one row per joint."""
    fig, axes = figures.fixed_grid(2, len(adaptive), 10.0, 5.6, title, col_gap=1.1, sharex=True)
    for col, c in enumerate(adaptive):
        table = runs[c][0]
        u = figures.output_unit(c, "k_hat")
        axes[0][col].set_title(get_controller(c).label, fontsize=9)
        for j, ax in zip((1, 2), axes[:, col]):
            ax.plot(table["time"], table[f"controller.k_hat[{j}]"], **figures.line_kw(c))
            ax.set_ylabel(f"joint {j}: k_hat [{u}]")
            ax.grid(True, alpha=0.3)
        axes[-1][col].set_xlabel("time t [s]")
    figures.grid_title(fig, title)
    figures.legend_below(fig, axes)
    return fig


VAN_SIGNALS = (  # (label, colour) of de = dqd - dq, u_bar (eq. 34) and |de|^(1 - c_bar_2)
    ("de [rad/s]", "#000000"),
    ("u_bar [rad/s²]", "#D55E00"),
    ("|de|^(1-c̄₂)\n[(rad/s)^(1-c̄₂)]", "#0072B2"),
)


def _van_signals(table: Table, j: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return (np.asarray(table[f"reference.dqd[{j}]"] - table[f"plant.dq[{j}]"]),
            np.asarray(table[f"controller.u_bar[{j}]"]), np.asarray(table[f"controller.singular_term[{j}]"]))


def _van(table: Table, title: str) -> Any:
    """Van's de, u_bar and singular element over the whole run: a row per signal and joint."""
    t = np.asarray(table["time"])
    labels = [f"joint {j}: {name}" for j in (1, 2) for name, _ in VAN_SIGNALS]
    fig, axes, windows = figures.phase_grid(labels, float(t[-1]), title, row_height=1.45)
    for j in (1, 2):
        for k, (y, (_, colour)) in enumerate(zip(_van_signals(table, j), VAN_SIGNALS)):
            figures.plot_windows(axes[3 * (j - 1) + k], windows, t, y, color=colour, lw=0.8)
    return fig


def _van_zoom(table: Table, title: str, half_width: float = 0.04) -> Any:
    """De, u_bar and the singular element around the largest steady-phase spike, one column per joint.

    Vertical lines mark the zero crossings of de (linear interpolation between samples).
    """
    t = np.asarray(table["time"])
    fig, axes = figures.fixed_grid(3, 2, 10.0, 7.5, title, col_gap=1.2, bottom=0.6, left=1.1)
    for j in (1, 2):
        de, ub, sg = signals = _van_signals(table, j)
        idx = np.flatnonzero(t > STEADY_FROM)
        if not idx.size:
            idx = np.arange(len(t))
        kmax = idx[np.argmax(sg[idx])]
        sel = (t >= t[kmax] - half_width) & (t <= t[kmax] + half_width)
        k = np.flatnonzero(sel[:-1] & sel[1:] & (np.sign(de[:-1]) != np.sign(de[1:])))
        crossings = t[k] + (t[k + 1] - t[k]) * de[k] / (de[k] - de[k + 1])
        for row, (y, (name, colour)) in enumerate(zip(signals, VAN_SIGNALS)):
            ax = axes[row][j - 1]
            ax.plot(t[sel], y[sel], color=colour, lw=1.0, marker=".", ms=3)
            for tc in crossings:
                ax.axvline(tc, color="0.6", lw=0.7, ls=":", zorder=0)
            ax.set_ylabel(name)
            ax.grid(True, axis="y", alpha=0.3)
            ax.tick_params(labelsize=8)
        axes[0][j - 1].axhline(0.0, color="0.3", lw=0.6)
        axes[0][j - 1].set_title(f"joint {j}: {len(crossings)} zero crossings of de (dotted lines)", fontsize=9)
        axes[-1][j - 1].set_xlabel("time t [s]")
    figures.grid_title(fig, title)
    return fig
