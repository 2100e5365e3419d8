"""``REPORT.md`` of ``cable-cosim compare``: the paper's claims of section 4.2, one by one, against the runs.

Every claim names the figure that shows it and is judged from the metrics of the runs that ended ok
(:mod:`master.results.metrics`), with their numbers. A claim whose data are missing says which and is
not judged: a run too short for a steady phase (t > 2 s), a run that failed or diverged, a controller
that never reached the tolerance, an adaptive gain without steps of the kind the claim is about.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..config import RunSpec
from ..registry import controllers as registered
from ..results.files import atomic_write
from ..results.metrics import METRICS, REACH_TOL, STEADY_FROM

COUPLING_NAMES = {"gauss-seidel": "Gauss-Seidel", "jacobi": "Jacobi", "dependency": "dependency-ordered"}
#: the figures of a scenario, in the order of master.studies.compare.scenario_figures
FIGURE_KINDS = ("tracking", "error", "control", "k_hat", "tde", "van", "van_zoom")
#: their file names after the number: figNN_<scenario>_<suffix>.png
FIGURE_SUFFIXES = ("tracking", "tracking_error", "control", "k_hat", "tde_error", "van_singular", "van_singular_zoom")
FIGURES = {  # scenario -> the paper's figure numbers, in the order of FIGURE_KINDS
    "sine": (3, 4, 5, 6, 7, 8, 9),
    "triangle": (10, 11, 12, 13, 14, 15, 16),
}


def figure_names(s: str) -> list[str]:
    """The file names of scenario ``s``'s figures, in the order of :data:`FIGURE_KINDS`."""
    return [f"fig{n:02d}_{s}_{suffix}.png" for n, suffix in zip(FIGURES[s], FIGURE_SUFFIXES)]


Tables = Mapping[tuple[str, str], tuple[Mapping[str, Any], Mapping[str, Any]]]
Rows = Sequence[Mapping[str, Any]]


def _fmt(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, int):
        return str(v)
    return f"{v:.4g}"


def markdown_table(rows: Rows, cols: Sequence[str] = (
        "rms_e", "rms_e_steady", "max_abs_e_steady", "t_reach", "rms_tau", "max_abs_tau", "rms_tau_steady",
        "max_abs_tau_steady", "chattering", "k_hat_final", "k_hat_max", "tde_err_max", "tde_err_rms_steady",
        "singular_max", "singular_gt_10", "singular_gt_100")) -> str:
    """The metrics as a Markdown table, each metric's unit in its column header."""
    units = {c: "rad/s² or rad/s" if c.startswith("k_hat") else METRICS[c][0] for c in cols}
    head = ["scenario", "controller", "joint", *(f"{c} [{units[c]}]" for c in cols)]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        lines.append("| " + " | ".join([r["scenario"], r["controller"], str(r["joint"])]
                                       + [_fmt(r[c]) for c in cols]) + " |")
    return "\n".join(lines) + "\n"


def metric_definitions() -> str:
    """The definitions of the metrics table, as a Markdown list."""
    lines = [f"- `{name}` [{u}]: {text}." for name, (u, text) in METRICS.items()]
    return ("Per joint, over the recorded rows t_k = k h (t_0 = 0 included); an empty cell: not defined for "
            "that controller.\n\n" + "\n".join(lines) + "\n")


def _get(rows: Rows, s: str, c: str, j: int, key: str) -> Any:
    for r in rows:
        if r["scenario"] == s and r["controller"] == c and r["joint"] == j:
            return r[key]
    return None


class _Scenario:
    """The runs of one scenario as the claims read them: labels, the ok ones, the others and why."""

    def __init__(self, s: str, rows: Rows, tables: Tables, figure_files: Mapping[str, Sequence[str]],
                 planned: Sequence[str]) -> None:
        self.s, self.rows = s, rows
        self.names = {c: spec.label for c, spec in registered().items()}
        self.tables = {c: tables[(s, c)] for c in registered() if (s, c) in tables}
        self.ok = [c for c, (_, meta) in self.tables.items() if meta["status"] == "ok"]
        self.not_ok = {c: f"{meta['status']}: {meta['message']}" for c, (_, meta) in self.tables.items()
                       if meta["status"] != "ok"}
        self.not_ok.update({c: "no result" for c in planned if c not in self.tables})
        self.figures = dict(zip(FIGURE_KINDS, figure_files.get(s, ())))

    def fig(self, *kinds: str) -> str:
        return " and ".join(f"`{self.figures[k]}`" for k in kinds if k in self.figures)

    def shows(self, *kinds: str) -> str:
        return f" Shown in {self.fig(*kinds)}." if self.fig(*kinds) else ""

    def missing(self, controllers: Sequence[str]) -> str:
        """``" (not judged with X: diverged: ...)"`` for the listed controllers whose runs did not end ok."""
        gone = [f"{self.names[c]} ({self.not_ok[c]})" for c in controllers if c in self.not_ok]
        return f" Not in the verdict: {'; '.join(gone)}." if gone else ""

    def metric(self, c: str, j: int, key: str) -> Any:
        return _get(self.rows, self.s, c, j, key)


#: what the accuracy verdicts above rest on, and where a fair one is
AT_TABLE_1 = ("These verdicts compare the laws at Table 1's gains, which nobody tuned with the same care: they say "
              "which law is more accurate at those gains, not which law is better. `cable-cosim tune "
              "studies/tune_fair.toml` tunes every law with the same budget over an analogous space; its REPORT.md "
              "gives each law's front of accuracy against torque and the most accurate gains at equal peak torque, "
              "checked on the triangle and on Monte Carlo plants (README, 'Fair comparison').")


def _claim_steady(sc: _Scenario, t_end: float) -> list[str]:
    out = ["**Claim: the proposed control gives the smallest steady-phase tracking error.**"
           + sc.shows("error") + "\n"]
    if t_end <= STEADY_FROM:
        return out + [f"- Not judged: the runs end at t = {t_end:g} s, before the steady phase "
                      f"(t > {STEADY_FROM:g} s).\n"]
    if "pid_fontsm" not in sc.ok:
        return out + [f"- Not judged: the proposed control's run gave no steady phase "
                      f"({sc.not_ok.get('pid_fontsm', 'not run')}).\n"]
    for j in (1, 2):
        vals = {c: v for c in sc.ok if (v := sc.metric(c, j, "rms_e_steady")) is not None}
        order = sorted(vals, key=vals.__getitem__)
        rank = ", ".join(f"{sc.names[c]} {vals[c]:.3g} rad" for c in order)
        verdict = "holds" if order[0] == "pid_fontsm" else f"does NOT hold: smallest is {sc.names[order[0]]}"
        out.append(f"- joint {j}, steady RMS of e (ascending): {rank}. The claim {verdict}."
                   + sc.missing(list(registered())) + "\n")
    out.append(f"- {AT_TABLE_1}\n")
    return out


def _claim_pids(sc: _Scenario, t_end: float) -> list[str]:
    out = ["\n**Claim: the PIDs converge fastest at the start but oscillate there, and are the worst in the "
           "steady phase.**" + sc.shows("error", "control") + "\n"]
    pids = [c for c in ("pid1", "pid2") if c in sc.ok]
    if not pids:
        return out + ["- Not judged: no PID run ended ok." + sc.missing(["pid1", "pid2"]) + "\n"]
    for j in (1, 2):
        reach = {c: sc.metric(c, j, "t_reach") for c in sc.ok}
        rtxt = ", ".join(f"{sc.names[c]} {t:.3g} s" if t is not None else f"{sc.names[c]} never"
                         for c, t in reach.items())
        reached = [c for c in reach if reach[c] is not None]
        if not reached:
            fast = f"no run's |e| fell below {REACH_TOL:g} rad before t = {t_end:g} s: the fastest-start part is " \
                   "not judged"
        else:
            fastest = min(reached, key=lambda c: reach[c])
            fast = f"fastest: {sc.names[fastest]} -> the fastest-start part " \
                   f"{'holds' if fastest in pids else 'does NOT hold'}"
        steady = {c: v for c in sc.ok if (v := sc.metric(c, j, "rms_e_steady")) is not None}
        if t_end <= STEADY_FROM:
            worst = f"the worst-steady part is not judged: the runs end at t = {t_end:g} s, before the steady phase"
        elif len(steady) <= len(pids):
            worst = "the worst-steady part is not judged: no other controller's run to compare with ended ok"
        else:
            worst2 = sorted(steady, key=steady.__getitem__)[-len(pids):]
            worst = f"the {'two ' if len(pids) == 2 else ''}worst steady RMS: " \
                    f"{', '.join(sc.names[c] for c in worst2)} -> the worst-steady part " \
                    f"{'holds' if set(worst2) == set(pids) else 'does NOT hold'}"
        out.append(f"- joint {j}, first time |e| < {REACH_TOL:g} rad: {rtxt}; {fast}; {worst}."
                   + (sc.missing(list(registered())) if j == 2 else "") + "\n")
    for c in pids:
        table = sc.tables[c][0]
        t = np.asarray(table["time"])
        e = np.asarray(table["reference.qd[1]"]) - np.asarray(table["plant.q[1]"])
        early = t < STEADY_FROM
        window = f"t < {STEADY_FROM:g} s" if t_end > STEADY_FROM else f"the whole run (t <= {t_end:g} s)"
        changes = int(np.count_nonzero(np.diff(np.sign(e[early])) != 0))
        low = float(e[early].min())
        below = f"overshoot below zero: min e = {low:.3g} rad" if low < 0 else \
            f"e stays above zero (min e = {low:.3g} rad): no overshoot below zero"
        out.append(f"- {sc.names[c]}, joint 1, {window}: e changes sign {changes} times; {below}; peak |tau| "
                   f"{sc.metric(c, 1, 'max_abs_tau'):.4g} N.m.\n")
    return out


def _claim_van(sc: _Scenario) -> list[str]:
    if "pid_nftsm" not in sc.tables:
        return []
    out = ["\n**Claim: Van's adaptive gain never decreases and keeps growing (over-estimation).**"
           + sc.shows("k_hat") + "\n"]
    if "pid_nftsm" not in sc.ok:
        return out + [f"- Not judged: Van's run did not end ok ({sc.not_ok['pid_nftsm']}).\n"]
    table = sc.tables["pid_nftsm"][0]
    t = np.asarray(table["time"])
    for j in (1, 2):
        k = np.asarray(table[f"controller.k_hat[{j}]"])
        nondecr = bool(np.all(np.diff(k) >= 0))
        half = t >= t[-1] / 2
        growth = "the run is too short for a growth rate over its second half"
        if half.sum() > 1 and t[-1] > t[half][0]:
            rate = (k[-1] - k[half][0]) / (t[-1] - t[half][0])
            growth = f"mean growth rate over the second half of the run {rate:.3g} rad/s²"
        verdict = "holds" if nondecr and k[-1] > k[0] else "does NOT hold"
        out.append(f"- joint {j}: k_hat from {k[0]:.4g} to {k[-1]:.4g} (max {k.max():.4g}); non-decreasing: "
                   f"{'yes' if nondecr else 'NO'}; {growth}. The claim {verdict}.\n")
    out.append("\n**Claim: Van's singular element |de|^(1-c_bar_2) spikes when de crosses zero.**"
               + sc.shows("van", "van_zoom") + "\n")
    for j in (1, 2):
        de = np.asarray(table[f"reference.dqd[{j}]"]) - np.asarray(table[f"plant.dq[{j}]"])
        sg = np.asarray(table[f"controller.singular_term[{j}]"])
        crossings = np.flatnonzero(np.diff(np.sign(de)) != 0)
        if not crossings.size:
            out.append(f"- joint {j}: de never crosses zero in the run (|de|^(1-c2) max {sg.max():.4g}): not "
                       "judged.\n")
            continue
        at_cross = np.maximum(sg[crossings], sg[crossings + 1])
        out.append(f"- joint {j}: de crosses zero {crossings.size} times; |de|^(1-c2) max {sg.max():.4g}, median "
                   f"{float(np.median(sg)):.3g}, median at a crossing {float(np.median(at_cross)):.3g}; steps above "
                   f"10: {sc.metric('pid_nftsm', j, 'singular_gt_10')}, above 100: "
                   f"{sc.metric('pid_nftsm', j, 'singular_gt_100')}.\n")
    return out


def _claim_proposed_gain(sc: _Scenario) -> list[str]:
    if "pid_fontsm" not in sc.tables:
        return []
    out = ["\n**Claim: the proposed k_hat rises when |s2| is large and falls quickly when |s2| < Phi.**"
           + sc.shows("k_hat") + "\n"]
    if "pid_fontsm" not in sc.ok:
        return out + [f"- Not judged: the proposed control's run did not end ok ({sc.not_ok['pid_fontsm']}).\n"]
    table, meta = sc.tables["pid_fontsm"]
    params = meta["parameters"]["controller"]
    for j in (1, 2):
        k = np.asarray(table[f"controller.k_hat[{j}]"])
        s2 = np.abs(np.asarray(table[f"controller.s2[{j}]"]))
        dk = np.diff(k)
        big, small = s2[:-1] >= params[f"Phi[{j}]"], s2[:-1] < params[f"Phi[{j}]"]
        inside = (k[:-1] > params[f"k_1_min[{j}]"]) & (k[:-1] < params[f"k_1_max[{j}]"])
        rose = f"k_hat rose in {100 * np.mean(dk[big] > 0):.0f} % of them" if big.any() else "none to judge"
        fell = f"k_hat fell in {100 * np.mean(dk[small & inside] < 0):.0f} % of them" if (small & inside).any() \
            else "none to judge"
        out.append(f"- joint {j}: steps with |s2| >= Phi: {int(big.sum())}, {rose}; steps with |s2| < Phi strictly "
                   f"inside the bounds: {int((small & inside).sum())}, {fell}; k_hat range [{k.min():.4g}, "
                   f"{k.max():.4g}], final {k[-1]:.4g}.\n")
    return out


def write_report(rows: Rows, tables: Tables, out_dir: Path, spec: RunSpec, wall: float, jobs: int,
                 drawn: bool = True, planned: Mapping[str, Sequence[str]] | None = None) -> Path:
    """``REPORT.md``: the paper's claims of section 4.2, one by one, against the runs of ``spec``'s settings.

    ``tables``: (scenario, controller) -> (table, sidecar) of the runs that gave rows; the claims name the
    figures of :func:`figure_names` (``drawn``: whether they were drawn);
    ``planned``: scenario -> the controllers run (those without a table are named as missing).
    """
    figure_files = {s: figure_names(s) for s in FIGURES}
    n_l = spec.tde_delay_steps
    out = ["# The paper's comparison (section 4), reproduced through the FMUs\n",
           f"Generated by `cable-cosim compare`: {spec.stop_time:g} s per run, h = {spec.step * 1e3:g} ms, "
           f"L = {n_l} step{'s' if n_l > 1 else ''}, {COUPLING_NAMES[spec.coupling]} coupling, "
           + ("" if spec.fmi_version == 2 else f"the FMI {spec.fmi_version}.0 FMUs, ")
           + f"Table 1 parameters unchanged. Wall time of the whole comparison: {wall:.1f} s with {jobs} parallel "
           "process(es). The "
           "metrics (`metrics.csv`, `metrics.md`) are defined at the end of this report. Verdicts below are "
           "computed from the metrics of the runs that ended ok; a claim whose data are missing says so and is "
           "not judged. Each claim names the figure that shows it"
           + ("" if drawn else " (not drawn: `--no-plot`; `cable-cosim compare` without it draws them)") + ".\n"]
    present = sorted({c for (_, c) in tables})
    for s in ("sine", "triangle"):
        listed = list((planned or {}).get(s, ()))
        if not any((s, c) in tables for c in registered()) and not listed:
            continue
        sc = _Scenario(s, rows, tables, figure_files, listed)
        out.append(f"\n## Simulation {'one (sine)' if s == 'sine' else 'two (triangle)'}\n\n")
        if sc.not_ok:
            out.append("Runs that did not end ok (their rows are in the figures, not in the verdicts): "
                       + "; ".join(f"{sc.names[c]}: {why}" for c, why in sc.not_ok.items()) + ".\n\n")
        t_end = min((float(np.asarray(sc.tables[c][0]["time"])[-1]) for c in sc.ok), default=0.0)
        for claim in (_claim_steady(sc, t_end), _claim_pids(sc, t_end), _claim_van(sc), _claim_proposed_gain(sc)):
            out += claim
    out.append("\n## Metrics\n\n")
    out.append(markdown_table(rows))
    out.append("\n" + metric_definitions())
    if present:
        names = {c: spec.label for c, spec in registered().items()}
        out.append("\nControllers: " + "; ".join(f"`{c}` = {names[c]}" for c in registered() if c in present)
                   + ".\n")
    path = out_dir / "REPORT.md"
    atomic_write(path, lambda f: f.write("".join(out)))
    return path
