"""The summary of a study's ``runs.csv``: ``SUMMARY.md`` and figures.

- ``SUMMARY.md``: per controller x scenario the number of runs, the share that failed or
  diverged, and the median, p90 and max of the steady-phase RMS error (t > 2 s) per joint
  over the ok runs; for a Monte Carlo study, the influence of each varied parameter on the
  steady RMS error (Spearman rank correlation per controller; first-order and total Sobol
  indices from SALib when the study samples with ``sampling = "sobol"``).
- ``steady_rms_box.png``: box plots of the steady RMS error per controller and scenario, one
  panel per joint, log axis.
- ``steady_rms_vs_<name>.png``: the steady RMS error of joint 1 against each varied parameter, of a
  grid or a Monte Carlo study (colour: controller, marker: scenario).

An empty cell of SUMMARY.md says why it is empty: a rho needs at least 3 ok runs in which both the
parameter and the error take more than one value; Sobol indices need a ``sampling = "sobol"`` design
whose every run ended ok.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from ..results.files import atomic_write
from .spec import Study, sobol_problem

METRIC = "rms_e_steady"


def quantile(x: np.ndarray, p: float) -> float:
    """The ``p`` quantile of ``x`` (numpy's linear interpolation), NaN for no value."""
    return float(np.quantile(x, p)) if x.size else math.nan


def summary_rows(df: Any, study: Study) -> list[dict[str, Any]]:
    """Per controller x scenario: runs, failed share, and median/p90/max steady RMS per joint (ok runs)."""
    rows = []
    for c in study.controllers:
        for s in study.scenarios:
            sel = df[(df["controller"] == c) & (df["scenario"] == s)]
            ok = sel[sel["status"] == "ok"]
            r: dict[str, Any] = {"controller": c, "scenario": s, "runs": len(sel),
                                 "failed": int((sel["status"] == "failed").sum()),
                                 "diverged": int((sel["status"] == "diverged").sum())}
            for j in (1, 2):
                x = ok[f"{METRIC}[{j}]"].dropna().to_numpy(dtype=float)
                r[f"median[{j}]"], r[f"p90[{j}]"] = quantile(x, 0.5), quantile(x, 0.9)
                r[f"max[{j}]"] = float(x.max()) if x.size else math.nan
            rows.append(r)
    return rows


def _spearman(x: np.ndarray, y: np.ndarray) -> float:
    import pandas as pd
    if _undefined(x, y):
        return math.nan
    return float(pd.Series(x).rank().corr(pd.Series(y).rank()))


def _undefined(x: np.ndarray, y: np.ndarray) -> str:
    """Why Spearman's rho of (x, y) is not defined ("" if it is)."""
    if len(x) < 3:
        return f"{len(x)} ok run(s) with a steady-phase error: Spearman's rho needs at least 3"
    if np.ptp(x) == 0:
        return "the parameter takes one value in these runs"
    if np.ptp(y) == 0:
        return "the error takes one value in these runs"
    return ""


def influence(df: Any, study: Study) -> list[dict[str, Any]]:
    """Spearman rank correlation of each varied parameter with the steady RMS error, per controller x scenario;
    ``note`` says why a rho is empty (NaN)."""
    out = []
    for c, s in ((c, s) for c in study.controllers for s in study.scenarios):
        ok = df[(df["controller"] == c) & (df["scenario"] == s) & (df["status"] == "ok")]
        for name in study.varied:
            r: dict[str, Any] = {"controller": c, "scenario": s, "parameter": name}
            why = {}
            for j in (1, 2):
                sub = ok[[name, f"{METRIC}[{j}]"]].dropna()
                x, y = sub[name].to_numpy(dtype=float), sub[f"{METRIC}[{j}]"].to_numpy(dtype=float)
                r[f"rho[{j}]"] = _spearman(x, y)
                why[j] = _undefined(x, y)
            r["note"] = why[1] if why[1] == why[2] else "; ".join(f"joint {j}: {w}" for j, w in why.items() if w)
            out.append(r)
    return out


def sobol_indices(df: Any, study: Study) -> list[dict[str, Any]]:
    """First-order (S1) and total (ST) Sobol indices of log10 steady RMS (joint 1), per controller x scenario.

    Needs every run of the design ok (SALib's estimator uses the design's order; design rows that
    give the same run share its result); a cell with a failed run, and a study with a grid, are left out.
    """
    from SALib.analyze import sobol

    out: list[dict[str, Any]] = []
    if study.grid:
        return out
    problem = sobol_problem(study.distributions)
    for c in study.controllers:
        for s in study.scenarios:
            sel = df[(df["controller"] == c) & (df["scenario"] == s)]
            value = dict(zip(sel["run_id"], sel[f"{METRIC}[1]"].where(sel["status"] == "ok")))
            ids = study.sample_ids[(c, s, ())]
            y = np.log10(np.array([value.get(r, np.nan) for r in ids], dtype=float))
            if not np.isfinite(y).all():
                continue
            res = sobol.analyze(problem, y, calc_second_order=False)
            for k, name in enumerate(problem["names"]):
                out.append({"controller": c, "scenario": s, "parameter": name, "S1": float(res["S1"][k]),
                            "ST": float(res["ST"][k])})
    return out


def _g(v: float) -> str:
    return "" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.3g}"


def write_report(df: Any, study: Study, out_dir: Path) -> list[Path]:
    """Write SUMMARY.md and the figures into ``out_dir``; return the figure paths."""
    rows = summary_rows(df, study)
    lines = [f"# Study {study.path}", "",
             f"{len(df)} runs: {len(study.controllers)} controllers x {len(study.scenarios)} scenarios"
             + (f" x {math.prod(len(v) for v in study.grid.values())} grid points" if study.grid else "")
             + (f" x {len(study.draws)} samples ({study.sampling})" if study.distributions else "")
             + f", {study.stop_time:g} s each at h = {study.step:g} s, {study.coupling} coupling"
             + ("" if study.fmi_version == 2 else f", the FMI {study.fmi_version}.0 FMUs") + ".", "",
             "Steady-phase RMS tracking error (t > 2 s) [rad] over the ok runs:", "",
             "| controller | scenario | runs | failed | diverged | median[1] | p90[1] | max[1] | median[2] | p90[2] "
             "| max[2] |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        n = max(r["runs"], 1)
        lines.append(f"| {r['controller']} | {r['scenario']} | {r['runs']} | {100 * r['failed'] / n:.1f} % "
                     f"| {100 * r['diverged'] / n:.1f} % | " + " | ".join(
                         _g(r[f"{k}[{j}]"]) for j in (1, 2) for k in ("median", "p90", "max")) + " |")
    if not study.varied:
        lines += ["", "No parameter varies between the runs: there is no influence to rank."]
    elif len(df) > 2:
        lines += ["", "Influence on the steady RMS error: Spearman rank correlation over the ok runs, per controller "
                      "and scenario, strongest (joint 1) first; an empty rho: the note says why:", "",
                  "| controller | scenario | parameter | rho[1] | rho[2] | note |", "|---|---|---|---|---|---|"]
        order = {c: k for k, c in enumerate(study.controllers)}
        for r in sorted(influence(df, study), key=lambda r: (order[r["controller"]], r["scenario"],
                                                             -abs(np.nan_to_num(r["rho[1]"])))):
            lines.append(f"| {r['controller']} | {r['scenario']} | {r['parameter']} | {_g(r['rho[1]'])} "
                         f"| {_g(r['rho[2]'])} | {r['note']} |")
    else:
        lines += ["", f"Influence of the parameters: not ranked: Spearman's rank correlation needs at least 3 runs "
                      f"per controller and scenario, and this study has {len(df)} run(s)."]
    if study.sampling == "sobol":
        idx = sobol_indices(df, study)
        lines += ["", "Sobol indices of log10 steady RMS error, joint 1 (SALib, first order S1 and total ST):", "",
                  "| controller | scenario | parameter | S1 | ST |", "|---|---|---|---|---|"]
        for r in idx:
            lines.append(f"| {r['controller']} | {r['scenario']} | {r['parameter']} | {_g(r['S1'])} | {_g(r['ST'])} |")
        done = {(r["controller"], r["scenario"]) for r in idx}
        left = [f"{c} {s}" for c in study.controllers for s in study.scenarios if (c, s) not in done]
        if left:
            lines += ["", f"No Sobol indices for {', '.join(left)}: SALib's estimator needs every run of the design "
                          "to end ok with a steady phase, and some did not."]
    elif study.varied:
        lines += ["", "Sobol indices: computed for a Monte Carlo study with sampling = \"sobol\" (SALib's design) "
                      "only; this study " + ("is a grid" if not study.distributions else "samples at random") + "."]
    atomic_write(out_dir / "SUMMARY.md", lambda f: f.write("\n".join(lines) + "\n"))
    return make_figures(df, study, out_dir)


def make_figures(df: Any, study: Study, out_dir: Path) -> list[Path]:
    from ..results.figures import new_figure
    from ..results.figures import save as save_png

    paths: list[Path] = []
    ok = df[df["status"] == "ok"]
    if not (ok[[f"{METRIC}[1]", f"{METRIC}[2]"]].to_numpy(dtype=float) > 0).any():
        return paths  # no steady phase (runs of 2 s or less) or no ok run: nothing to plot

    def save(fig: Any, name: str) -> None:
        fig.tight_layout()
        paths.append(save_png(fig, out_dir / name, dpi=100))

    fig = new_figure(figsize=(max(6.0, 1.1 * len(study.controllers) * len(study.scenarios)), 4.2))
    axes = fig.subplots(1, 2)
    for j, ax in zip((1, 2), axes):
        data, labels = [], []
        for s in study.scenarios:
            for c in study.controllers:
                x = ok[(ok["controller"] == c) & (ok["scenario"] == s)][f"{METRIC}[{j}]"].dropna()
                data.append(x[x > 0].to_numpy(dtype=float))
                labels.append(f"{c}\n{s}")
        ax.boxplot(data, showfliers=True)
        ax.set_xticks(range(1, len(labels) + 1), labels, rotation=60, fontsize=7)
        ax.set_yscale("log")
        ax.set_ylabel(f"steady RMS e[{j}] [rad]")
        ax.grid(True, which="both", alpha=0.3)
    fig.suptitle(f"{study.path}: steady-phase RMS error per controller and scenario (ok runs)", fontsize=9)
    save(fig, "steady_rms_box.png")

    if study.varied:
        for name in study.varied:
            fig = new_figure(figsize=(6.5, 4.2))
            ax = fig.subplots()
            for k, c in enumerate(study.controllers):
                for s, marker in zip(study.scenarios, "o^sv"):
                    sub = ok[(ok["controller"] == c) & (ok["scenario"] == s)]
                    ax.scatter(sub[name], sub[f"{METRIC}[1]"], s=9, marker=marker, color=f"C{k}", alpha=0.7,
                               label=f"{c} {s}")
            ax.set_yscale("log")
            ax.set_xlabel(name)
            ax.set_ylabel("steady RMS e[1] [rad]")
            ax.grid(True, which="both", alpha=0.3)
            ax.legend(fontsize=7)
            safe = "".join(ch if ch.isalnum() or ch in "._" else "_" for ch in name)
            save(fig, f"steady_rms_vs_{safe}.png")
    return paths
