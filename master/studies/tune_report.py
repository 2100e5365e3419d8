"""The report of a tune: its Pareto fronts, hypervolumes, torque budgets, validation and reproduction lines.

Read from ``trials.csv`` and ``validation.csv`` (:mod:`master.studies.tune`), written into the tune's folder:

- ``pareto.csv`` (the file's objectives) and ``pareto_2.csv``, ... (the other objective sets of its
  searches): each law's feasible, non-dominated trials (:func:`master.studies.pareto.feasible_front`),
  with the columns of ``trials.csv``. A law's front is the union of every trial evaluated for it, by
  every search; its Table 1 point is not part of it.
- **Hypervolume** on one normalisation and one reference point for every law: objective ``f_k``
  becomes ``z_k = (log10 f_k - log10 ideal_k) / (log10 ref_k - log10 ideal_k)``, with ``ideal_k``
  the least value on any law's front and ``ref_k`` the file's ``[[constraint]]`` maximum on that
  objective, else 1.1 x the largest value on any law's front; the hypervolume against z = (1, ..., 1)
  is then between 0 and 1 (:func:`master.studies.pareto.hypervolume`).
- ``REPORT.md``: the claims, one by one: the fronts; the most accurate feasible trial under each
  budget of the effort objective, and whether each budget's winner was the same with the first half, two
  thirds and all of the trials; the hypervolumes; where Table 1's gains sit; training against
  validation (median and p90); whether the budget was enough (hypervolume against trials, spread
  over seeds, one search's front dominated by another's); the gains of each law's most accurate
  feasible trial as ``cable-cosim run --set`` lines and a TOML ``[fixed]`` block.
- Figures: ``fronts.png`` (``fronts_2.png``, ...): every law's front on one axis, accuracy (log)
  against effort, Table 1 points marked; ``hypervolume.png``; ``validation.png``.
"""
from __future__ import annotations

import math
import shlex
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..config import RunSpec
from ..results.files import atomic_write, writing
from ..results.metrics import metric_unit
from ..results.units import write_units
from .pareto import non_dominated
from .report import quantile
from .study import RunsCsv
from .tune_figures import write_figures
from .tune_fronts import (
    best_under,
    budgets,
    dominated_front,
    first_trials,
    front,
    points,
    scale,
    table1,
    tuned,
    usable,
    validated,
    validation_of,
    volume_curve,
)
from .tune_spec import TABLE1, Objective, TuneSpec, trial_columns, trial_units


# ------------------------------------------------------------------ reproduction
def set_lines(tune: TuneSpec, row: Any) -> list[str]:
    """``cable-cosim run`` command lines (one per training scenario) that rerun a trial's training runs."""
    spec0 = tune.table1_runs(row["controller"])[0].spec
    defaults = RunSpec()
    opts = ["--stop-time", repr(spec0.stop_time)]
    for flag, value, default in (("--step", spec0.step, defaults.step),
                                 ("--tde-delay-steps", spec0.tde_delay_steps, defaults.tde_delay_steps),
                                 ("--coupling", spec0.coupling, defaults.coupling),
                                 ("--divergence-limit", spec0.divergence_limit, defaults.divergence_limit),
                                 ("--fmi", spec0.fmi_version, defaults.fmi_version)):
        if value != default:
            opts += [flag, repr(value) if isinstance(value, float) else str(value)]
    sets = []
    for name, value in overrides(tune, row).items():
        sets += ["--set", f"{name}={value!r}"]
    return [shlex.join(["cable-cosim", "run", "--controller", str(row["controller"]), "--scenario", s, *opts, *sets])
            for s in tune.train.scenarios]


def overrides(tune: TuneSpec, row: Any) -> dict[str, float | int]:
    """[train.fixed] and the trial's parameters, each typed as its parameter (int or float)."""
    spec = tune.table1_runs(row["controller"])[0].spec
    params = {p.name: (int(row[p.name]) if p.integer else float(row[p.name])) for p in tune.spaces[row["controller"]]}
    return {**dict(spec.overrides), **params}


def fixed_block(tune: TuneSpec, row: Any) -> str:
    """The trial's parameters as a TOML ``[fixed]`` block of a study file."""
    return "[fixed]\n" + "".join(f'"{k}" = {v!r}\n' for k, v in overrides(tune, row).items())


# ------------------------------------------------------------------ the report
def _g(v: Any) -> str:
    return "" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{float(v):.4g}"


def _unit(o: Objective) -> str:
    return metric_unit(o.metric)


def _controller_label(c: str) -> str:
    from ..registry import get_controller

    return get_controller(c).label


def write_report(tune: TuneSpec, out_dir: Path, meta: dict[str, Any]) -> list[Path]:
    """Write pareto*.csv, REPORT.md and the figures into ``out_dir``, and the fronts' :func:`summary` into
    ``meta["fronts"]``; return the paths written."""
    import pandas as pd

    from ..results.csv_file import read_csv

    trials = read_csv(out_dir / "trials.csv")
    vpath = out_dir / "validation.csv"
    validation = read_csv(vpath) if vpath.exists() else None
    columns, units = trial_columns(tune), trial_units(tune)
    paths: list[Path] = []
    fronts = tune.fronts()
    for k, objectives in enumerate(fronts):
        rows = [front(trials, c, objectives) for c in tune.controllers]
        name = "pareto.csv" if k == 0 else f"pareto_{k + 1}.csv"
        table = pd.concat(rows) if any(len(r) for r in rows) else trials.iloc[0:0]
        records = table[columns].astype(object).where(table[columns].notna(), None).to_dict("records")
        text = RunsCsv.line_of(dict(zip(columns, columns)), columns) + "".join(
            RunsCsv.line_of(r, columns) for r in records)
        atomic_write(out_dir / name, writing(text))
        write_units(out_dir / name, units)
        paths.append(out_dir / name)
    meta["fronts"] = summary(tune, trials)
    lines = _report_lines(tune, trials, validation, meta)
    atomic_write(out_dir / "REPORT.md", lambda f: f.write("\n".join(lines) + "\n"))
    paths.append(out_dir / "REPORT.md")
    return paths + write_figures(tune, trials, validation, out_dir)


def _report_lines(tune: TuneSpec, trials: Any, validation: Any, meta: dict[str, Any]) -> list[str]:
    fronts = tune.fronts()
    main = fronts[0]
    searches = sorted({s.name for s in tune.searches}, key=[s.name for s in tune.searches].index)
    seeds = sorted({s.seed for s in tune.searches})
    lines = [f"# Tune {tune.path}: every law tuned with the same budget", "",
             f"Laws: {', '.join(tune.controllers)}. Budget per law, the same for every law: "
             f"{', '.join(f'{s.trials} trials of {s.label} ({s.sampler})' for s in tune.searches)}; seeds "
             f"{', '.join(map(str, seeds))}. Training: {', '.join(tune.train.scenarios)}, {tune.train.stop_time:g} s "
             f"at h = {tune.train.step:g} s, {tune.train.coupling} coupling, "
             + ("" if tune.train.fmi_version == 2 else f"the FMI {tune.train.fmi_version}.0 FMUs, ")
             + "objectives the "
             f"{tune.over_scenarios} over the scenarios. Objectives (minimised): "
             f"{', '.join(f'`{o.label}` [{_unit(o)}]' for o in main)}. Feasible: ran ok and "
             + (", ".join(f"`{c.label}`" for c in tune.constraints) or "no constraint") + ".", "",
             "| law | parameters tuned | trials | refused | failed or diverged | feasible |",
             "|---|---|---|---|---|---|"]
    for c in tune.controllers:
        df = tuned(trials)
        df = df[df["controller"] == c]
        lines.append(f"| {c} | {len(tune.spaces[c])} | {len(df)} | {int((df['status'] == 'refused').sum())} | "
                     f"{int(df['status'].isin(['failed', 'diverged']).sum())} | {int(df['feasible'].sum())} |")
    for k, objectives in enumerate(fronts):
        lines += _front_claims(tune, trials, validation, objectives, k)
    lines += _validation_claim(tune, trials, validation, main)
    lines += _budget_claim(tune, trials, main, searches)
    lines += ["", "## The most accurate feasible gains of each law, to reproduce", "",
              f"Each law's feasible trial of least `{main[0].label}`: `cable-cosim run` with these options gives "
              "exactly its training metrics (trials.csv); the `[fixed]` block sets them in a study file."]
    for c in tune.controllers:
        best = best_under(trials, c, main, None) if len(main) >= 2 else _best1(trials, c, main)
        if best is None:
            lines += ["", f"- {c}: no feasible trial."]
            continue
        lines += ["", f"**{_controller_label(c)}** ({c}, {best['search']} trial {int(best['trial'])}, "
                      f"`{main[0].label}` = {_g(best[main[0].label])} {_unit(main[0])}):", "", "```sh",
                  *set_lines(tune, best), "```", "", "```toml", fixed_block(tune, best).rstrip("\n"), "```"]
    timing = meta.get("timing", {})
    lines += ["", f"Versions: {', '.join(f'{k} {v}' for k, v in meta.get('versions', {}).items())}. This session: "
              f"{timing.get('trials_done', 0)} trials in {_g(timing.get('wall_s'))} s on "
              f"{meta.get('cluster', {}).get('kind', '?')}. Files: trials.csv, pareto.csv, validation.csv, tune.json, "
              "fronts.png, hypervolume.png, validation.png."]
    return lines


def _best1(trials: Any, c: str, objectives: Sequence[Objective]) -> Any:
    rows = front(trials, c, objectives)
    return rows.iloc[0] if len(rows) else None


def _front_claims(tune: TuneSpec, trials: Any, validation: Any, objectives: Sequence[Objective], k: int) -> list[str]:
    acc = objectives[0]
    name = "pareto.csv" if k == 0 else f"pareto_{k + 1}.csv"
    fig = "fronts.png" if k == 0 else f"fronts_{k + 1}.png"
    what = " against ".join(f"`{o.label}`" for o in objectives)
    lines = ["", f"## Front {k + 1}: {what}", "", f"Each law's feasible non-dominated trials over every search "
             f"({name}, {fig}).", "",
             "| law | front points | most accurate | its " + (f"`{objectives[1].label}`" if len(objectives) > 1 else "")
             + " | least effort | its accuracy | hypervolume |", "|---|---|---|---|---|---|---|"]
    sc = scale(tune, trials, objectives)
    volumes = {}
    for c in tune.controllers:
        f = front(trials, c, objectives)
        volumes[c] = sc.volume(points(f, objectives)) if sc is not None else math.nan
        if not len(f):
            lines.append(f"| {c} | 0 | | | | | |")
            continue
        low = f.sort_values([o.label for o in objectives[1:2]] or [acc.label], kind="stable").iloc[0]
        effort = objectives[1].label if len(objectives) > 1 else acc.label
        lines.append(f"| {c} | {len(f)} | {_g(f.iloc[0][acc.label])} | {_g(f.iloc[0][effort])} | {_g(low[effort])} "
                     f"| {_g(low[acc.label])} | {_g(volumes[c])} |")
    if sc is not None:
        ranked = sorted(tune.controllers, key=lambda c: -np.nan_to_num(volumes[c]))
        lines += ["", "Hypervolume: every objective on a log scale, z = (log10 f - log10 ideal) / (log10 ref - log10 "
                      "ideal), against z = (1, ...); ideal = the least value on any law's front, ref = the file's "
                      "constraint maximum, else 1.1 x the largest value on any front. Here ideal = ("
                  + ", ".join(f"{v:.6g}" for v in sc.ideal) + ") and ref = ("
                  + ", ".join(f"{v:.6g}" for v in sc.reference) + ") in "
                  + ", ".join(f"{o.label} [{_unit(o)}]" for o in objectives) + ". Largest first: "
                  + ", ".join(f"{c} {_g(volumes[c])}" for c in ranked) + "."]
    if len(objectives) >= 2:
        lines += _table1_claim(tune, trials, objectives)
        lines += _budgets_table(tune, trials, validation, objectives)
        lines += _budget_winners_settled(tune, trials, objectives)
    return lines


def _table1_claim(tune: TuneSpec, trials: Any, objectives: Sequence[Objective]) -> list[str]:
    acc, effort = objectives[0].label, objectives[1].label
    lines = ["", "Where Table 1's gains sit (the Table 1 point of each law evaluated once on the training runs):", "",
             f"| law | Table 1 `{acc}` | Table 1 `{effort}` | front points dominating it | front's least `{acc}` at "
             "that effort | Table 1 / front | front's least effort at that accuracy |", "|---|---|---|---|---|---|---|"]
    for c in tune.controllers:
        t1 = table1(trials, c)
        if t1 is None or not np.isfinite([t1[acc], t1[effort]]).all():
            lines.append(f"| {c} | {'' if t1 is None else t1['status']} | | | | | |")
            continue
        f = points(front(trials, c, objectives), objectives)
        p = np.array([t1[o.label] for o in objectives], dtype=float)
        dom = int(np.sum(np.all(f <= p, axis=1) & np.any(f < p, axis=1))) if len(f) else 0
        at = f[f[:, 1] <= p[1]]
        best = float(at[:, 0].min()) if len(at) else math.nan
        cheap = f[f[:, 0] <= p[0]]
        least = float(cheap[:, 1].min()) if len(cheap) else math.nan
        lines.append(f"| {c} | {_g(p[0])} | {_g(p[1])} | {dom} | {_g(best)} | {_g(p[0] / best if best > 0 else None)}"
                     f" | {_g(least)} |")
    return lines


def _budgets_table(tune: TuneSpec, trials: Any, validation: Any, objectives: Sequence[Objective]) -> list[str]:
    acc, effort = objectives[0], objectives[1]
    values = budgets(tune, trials, effort)
    source = "[report.budgets]" if effort.label in tune.budgets else "the laws' Table 1 values"
    lines = ["", f"The most accurate feasible trial of each law with `{effort.label}` at most each budget ({source}), "
                 "from every search; validation: the median over its validation runs of each set.", ""]
    sets = _validation_sets(tune)
    lines += [f"| budget [{_unit(effort)}] | law | `{acc.label}` | `{effort.label}` | trial | "
              + " | ".join(f"validation {s}" for s in sets) + " |", "|---" * (5 + len(sets)) + "|"]
    for b in values:
        winners = budget_winners(tune, trials, objectives, b)
        lead = next(iter(winners), None)
        for c in tune.controllers:
            r = winners.get(c)
            if r is None:
                lines.append(f"| {b:g} | {c} | none feasible | | |" + " |" * len(sets))
                continue
            vals = _validation_medians(tune, r, validation, acc, sets)
            mark = " **(most accurate)**" if c == lead else ""
            lines.append(f"| {b:g} | {c}{mark} | {_g(r[acc.label])} | {_g(r[effort.label])} | {r['search']} "
                         f"{int(r['trial'])} | " + " | ".join(_g(v) for v in vals) + " |")
    return lines


SETTLED_AT = ((0.5, "1/2"), (2 / 3, "2/3"), (1.0, "all"))  # the fractions of the budget a winner is checked at


def budget_winners(tune: TuneSpec, trials: Any, objectives: Sequence[Objective], budget: float) -> dict[str, Any]:
    """Law -> its most accurate feasible trial within ``budget`` (:func:`best_under`), for the laws that have one,
    the most accurate first (table order on a tie)."""
    best = {c: r for c in tune.controllers if (r := best_under(trials, c, objectives, budget)) is not None}
    acc = objectives[0].label
    return dict(sorted(best.items(), key=lambda item: (float(item[1][acc]), tune.controllers.index(item[0]))))


def _budget_winners_settled(tune: TuneSpec, trials: Any, objectives: Sequence[Objective]) -> list[str]:
    """Whether each budget's most accurate law on training is settled: the same law with the first 2/3 of every
    search's trials as with all of them."""
    acc = objectives[0].label
    lines = ["", "How settled each budget's winner is on training: the most accurate law with the first half, "
                 "two thirds and all of every search's trials, and its lead at the full budget (the next law's "
                 f"`{acc}` over the winner's, minus 1). A winner that changed between two thirds and all of the "
                 "budget is not settled: more trials may change it again.", "",
             f"| budget [{_unit(objectives[1])}] | 1/2 | 2/3 | all | lead | settled |", "|---|---|---|---|---|---|"]
    for b in budgets(tune, trials, objectives[1]):
        ranked = {label: budget_winners(tune, first_trials(trials, f), objectives, b) for f, label in SETTLED_AT}
        final = list(ranked["all"].values())
        if not final:
            lines.append(f"| {b:g} | | | none feasible | | |")
            continue
        lead = ""
        if len(final) > 1:
            first, second = float(final[0][acc]), float(final[1][acc])
            lead = f"{_g(100 * (second / first - 1))} %" if first > 0 else ""
        at = [next(iter(ranked[label]), "none") for _, label in SETTLED_AT]
        lines.append(f"| {b:g} | " + " | ".join(at) + f" | {lead} | {'yes' if at[1] == at[2] else '**no**'} |")
    return lines


def _validation_sets(tune: TuneSpec) -> list[str]:
    if tune.validation is None:
        return []
    plants = ["nominal"] + (["mc"] if tune.validation.monte_carlo is not None else [])
    return [f"{s} {p}" for s in tune.validation.scenarios for p in plants]


def _validation_medians(tune: TuneSpec, row: Any, validation: Any, acc: Objective, sets: list[str]) -> list[float]:
    if validation is None or not sets:
        return [math.nan] * len(sets)
    v = validation_of(tune, row, validation)
    v = v[v["status"] == "ok"]
    out = []
    for s in sets:
        scenario, plant = s.rsplit(" ", 1)
        x = v[(v["scenario"] == scenario) & (v["plant"] == plant)][acc.label].dropna().to_numpy(dtype=float)
        out.append(quantile(x, 0.5))
    return out


def _validation_claim(tune: TuneSpec, trials: Any, validation: Any, objectives: Sequence[Objective]) -> list[str]:
    acc = objectives[0]
    lines = ["", "## Training against validation", ""]
    if validation is None or tune.validation is None:
        return lines + ["No [validate] section: the trials were not validated."]
    lines += [f"The validated trials (the most accurate points of each front, the budget winners, Table 1) on the "
              f"validation scenarios and plants they were not tuned on: `{acc.label}` in validation and its ratio to "
              "training, per run (a Monte Carlo plant is a run), over the ok runs (validation.png).", "",
              "| law | validation set | trials | runs | not ok | median | p90 | ratio median | ratio p90 | Table 1 "
              "median |", "|---|---|---|---|---|---|---|---|---|---|"]
    chosen = [r for r in validated(tune, trials) if r["search"] != TABLE1]
    for c in tune.controllers:
        mine = [r for r in chosen if r["controller"] == c]
        t1 = table1(trials, c)
        for s in _validation_sets(tune):
            scenario, plant = s.rsplit(" ", 1)
            vals, ratios, bad = [], [], 0
            for r in mine:
                v = validation_of(tune, r, validation)
                v = v[(v["scenario"] == scenario) & (v["plant"] == plant)]
                bad += int((v["status"] != "ok").sum())
                x = v[v["status"] == "ok"][acc.label].dropna().to_numpy(dtype=float)
                vals += list(x)
                if r[acc.label] and np.isfinite(r[acc.label]):
                    ratios += list(x / float(r[acc.label]))
            t1v = _validation_medians(tune, t1, validation, acc, [s])[0] if t1 is not None else math.nan
            a, q = np.array(vals), np.array(ratios)
            lines.append(f"| {c} | {s} | {len(mine)} | {len(vals) + bad} | {bad} | {_g(quantile(a, 0.5))} | "
                         f"{_g(quantile(a, 0.9))} | {_g(quantile(q, 0.5))} | {_g(quantile(q, 0.9))} | {_g(t1v)} |")
    return lines


def _budget_claim(tune: TuneSpec, trials: Any, objectives: Sequence[Objective], searches: list[str]) -> list[str]:
    lines = ["", "## Was the budget enough?", "",
             "Hypervolume of front 1 (normalised as above) after 25, 50, 75 and 100 % of each search's trials "
             "(hypervolume.png); a rise over the second half says that more trials would still move the front.", "",
             "| law | search | trials | 25 % | 50 % | 75 % | 100 % | rise over the second half |",
             "|---|---|---|---|---|---|---|---|"]
    sc = scale(tune, trials, objectives)
    if sc is None:
        return lines + ["", "No feasible trial: no hypervolume."]
    finals: dict[tuple[str, str], list[float]] = {}
    for c in tune.controllers:
        for s in tune.searches:
            curve = volume_curve(trials, c, s.label, objectives, sc, fractions=(0.25, 0.5, 0.75, 1.0))
            if not curve:
                continue
            at = [v for _, v in curve]
            rise = (at[3] - at[1]) / at[3] if at[3] > 0 else math.nan
            finals.setdefault((c, s.label.replace(f"/seed={s.seed}", "")), []).append(at[3])
            lines.append(f"| {c} | {s.label} | {curve[-1][0]} | " + " | ".join(_g(v) for v in at)
                         + (f" | {_g(100 * rise)} % |" if math.isfinite(rise) else " | |"))
    spread = [(c, family, v) for (c, family), v in finals.items() if len(v) > 1]
    if spread:
        lines += ["", "Spread over seeds (final hypervolume of each seed's search):", "",
                  "| law | search | seeds | min | median | max |", "|---|---|---|---|---|---|"]
        for c, family, v in spread:
            lines.append(f"| {c} | {family} | {len(v)} | {_g(min(v))} | {_g(float(np.median(v)))} | {_g(max(v))} |")
    for k, objs in enumerate(tune.fronts()):
        labels = [o.label for o in objs]
        # the searches whose sampler works on this front: those of these objectives, each over all its seeds
        names = [n for n in searches if any(s.name == n and [o.label for o in s.objectives] == labels
                                            for s in tune.searches)]
        for c in tune.controllers:
            df = tuned(trials)
            df = df[df["controller"] == c]
            by = {}
            for name in names:
                sub = df[df["search"].str.startswith(f"{name}/")]
                pts = points(sub, objs)[usable(sub, objs)]
                by[name] = pts[non_dominated(pts)] if len(pts) else pts
            for a in names:
                for b in names:
                    if a != b and dominated_front(by[a], by[b]):
                        lines += ["", f"- Front {k + 1}, {c}: the front of search {a} is dominated by that of {b}: "
                                      f"{a} had not converged within its budget."]
    return lines


def summary(tune: TuneSpec, trials: Any) -> list[dict[str, Any]]:
    """Per front: its objectives, the normalisation (ideal, reference) and each law's front size and
    hypervolume (tune.json's ``fronts``)."""
    out = []
    for objectives in tune.fronts():
        sc = scale(tune, trials, objectives)
        laws = {}
        for c in tune.controllers:
            f = front(trials, c, objectives)
            laws[c] = {"front_points": len(f), "hypervolume": sc.volume(points(f, objectives)) if sc else None}
        out.append({"objectives": [o.label for o in objectives],
                    "ideal": sc.ideal.tolist() if sc else None, "reference": sc.reference.tolist() if sc else None,
                    "laws": laws})
    return out
