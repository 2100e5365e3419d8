"""``cable-cosim tune``: every law tuned with the same budget by Optuna, its trials run on the study engine.

A tuning file (:mod:`master.studies.tune_spec`) names the laws, their search spaces, the objectives
and the budget. Python API::

    from master.studies.tune import run_tune
    trials = run_tune("studies/tune_small.toml", out="results/tune")   # a pandas DataFrame

- **Optuna, ask and tell.** Each law under each search (sampler and seed) is one Optuna study. The
  client asks a trial, submits its training runs (one per ``[train]`` scenario) as tasks of the
  Dask engine (:class:`master.studies.engine.RunTasks`: the same FMU shipping and reuse as a
  study), and tells the trial its objectives when its last run is back.
- **How the sampler is fed in parallel.** As many trials are in flight as the cluster has worker
  threads; when one finishes, it is told and a new one is asked, from the law whose search has asked
  the fewest trials (in file order on a tie), so that every law advances at the same pace. A trial
  asked while others are running is drawn without their results: TPE then uses a constant liar
  (running trials count as bad ones, so that it does not draw the same point again), NSGA-II draws
  from the last complete generation, random search needs nothing. With one worker every trial is
  told before the next is asked.
- **Seeds.** The sampler of trial ``n`` of a search is seeded with ``(seed, the search's label, n)``
  (numpy's SeedSequence), so a trial's draw depends only on them and on the trials told before it:
  with one worker the same file and seed give the same trials, and a resumed tune the trials of an
  uninterrupted one. Two searches never share draws (NSGA-II's first generation is not the random
  search's); the laws of one search do, as common random numbers.
- **Feasibility.** A trial that fails or diverges, whose objectives are not defined, or that breaks
  a ``[[constraint]]`` is infeasible and never enters a front. Optuna is told the constraints through
  :meth:`optuna.trial.Trial.set_constraint` (feasible when <= 0). Parameters the law refuses
  (``k_1_min >= k_1_max``) are a ``refused`` trial: recorded, not run, and not counted against the
  budget (at most ``trials`` of them per search). A diverged or refused trial is told as a complete
  one whose objectives are +inf and whose constraint ``diverged`` or ``refused`` is +inf, so that
  the samplers learn where the gains diverge or are refused (TPE puts it among the bad trials,
  NSGA-II ranks it after every run that ended); a failed trial, or one with an objective not
  defined, is told ``FAIL``.
- **Outputs** (``out``): ``trials.csv`` (one line per trial, appended and fsynced as it finishes;
  each law's Table 1 point first, as search ``table1``), ``optuna.journal`` (Optuna's
  JournalStorage), ``validation.csv`` (the front's trials on the validation scenarios and plants,
  appended as they finish), each table's units in ``<table>.units.json``
  (:func:`master.results.units.write_units`), ``tune.json`` (the file, searches, seeds, versions, budget, timing;
  written atomically) and the report of :mod:`master.studies.tune_report` (``pareto.csv``,
  ``REPORT.md``, figures).
- **Resume.** ``resume=True`` continues a tune after a crash, SIGKILL or SIGINT: the lines of
  ``trials.csv`` are kept as they are (a line cut short is dropped), and each trial Optuna asked but
  was never told is finished: with its line of ``trials.csv`` if it has one, else by evaluating its
  parameters again, under its own number. No trial is lost and none is evaluated twice; with one
  worker the resumed tune gives the trials of an uninterrupted one. SIGINT is held back while a
  trial is drawn and while it is written and told; a SIGKILL within the milliseconds of a draw
  leaves a trial without all its parameters, which is told ``FAIL``, recorded as ``interrupted``
  and not counted (the tune then draws the next trial under the next number).
"""
from __future__ import annotations

import contextlib
import dataclasses
import itertools
import json
import os
import signal
import threading
import time
import warnings
import zlib
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import DependencyError
from ..results.files import atomic_write, strict_json, versions
from ..results.metrics import METRIC_NAMES
from ..results.units import write_units
from .engine import PlannedRun, RunTasks, execute, fmu_payloads, open_client
from .study import RunsCsv, _Progress
from .tune_file import load_tune
from .tune_spec import (
    TABLE1,
    UNCOUNTED,
    Search,
    TuneError,
    TuneSpec,
    trial_columns,
    trial_units,
    validation_columns,
    validation_units,
)

JOURNAL = "optuna.journal"
INFEASIBLE = ("diverged", "refused")  # told as complete, infeasible trials: the constraint of that name
LOCK = ".tune.lock"


def optuna_module() -> Any:
    """Optuna, imported (DependencyError naming the install command if it is missing), its logging quiet."""
    try:
        import optuna
    except ImportError as exc:
        raise DependencyError(f"optuna, which samples the trials of a tune, cannot be imported ({exc}); install it "
                              "with: python -m pip install optuna") from None
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    return optuna


def sampler_for(search: Search, number: int, parallel: bool) -> Any:
    """The sampler that draws trial ``number`` of ``search``, seeded with (seed, the search's label, number): two
    searches never share their random draws, and the laws under one search do (common random numbers)."""
    optuna = optuna_module()
    seed = int(np.random.SeedSequence([search.seed, zlib.crc32(search.label.encode()), number]).generate_state(1)[0])
    if search.sampler == "nsga2":
        return optuna.samplers.NSGAIISampler(population_size=search.population_size, seed=seed)
    if search.sampler == "tpe":
        return optuna.samplers.TPESampler(seed=seed, constant_liar=parallel)
    return optuna.samplers.RandomSampler(seed=seed)


def trial_status(rows: Sequence[Mapping[str, Any]]) -> tuple[str, str]:
    """A trial's status (``failed`` if a run failed, else ``diverged`` if one diverged, else ``ok``) and message."""
    statuses = [r["status"] for r in rows]
    status = "ok" if all(s == "ok" for s in statuses) else "diverged" if all(
        s in ("ok", "diverged") for s in statuses) else "failed"
    message = "; ".join(f"{r['scenario']}: {r['message']}" for r in rows if r["status"] != "ok")
    return status, message


@dataclasses.dataclass
class _Slot:
    """One Optuna study: a law under one search, with its counts of trials asked and not counted."""

    controller: str
    search: Search
    study: Any
    distributions: dict[str, Any]
    asked: int = 0  # trials in the study: the next trial's number
    uncounted: int = 0  # refused, or killed before all their parameters were drawn

    @property
    def counted(self) -> int:
        return self.asked - self.uncounted

    def open(self) -> bool:
        return self.counted < self.search.trials and self.uncounted < self.search.trials


@dataclasses.dataclass
class _Pending:
    """A trial (or a Table 1 point: ``slot`` None) whose training runs are in flight."""

    controller: str
    search: str
    number: int
    params: dict[str, Any]
    runs: list[PlannedRun]
    slot: _Slot | None = None
    trial: Any = None  # the optuna Trial to set constraints on
    rows: list[dict[str, Any] | None] = dataclasses.field(default_factory=list)


class Tuner:
    """The trials of a tune: asked from Optuna, run on Dask, written to ``trials.csv`` and told."""

    def __init__(self, tune: TuneSpec, storage: Any, table: RunsCsv | None, written: Mapping[tuple, Mapping]) -> None:
        optuna = optuna_module()
        self.tune, self.table = tune, table
        self.rows: list[dict[str, Any]] = []
        self.loop_s: list[float] = []
        self.runs_done = 0
        self.slots: list[_Slot] = []
        for c in tune.controllers:
            distributions = {p.name: p.distribution() for p in tune.spaces[c]}
            for s in tune.searches:
                study = optuna.create_study(storage=storage, study_name=f"{c}|{s.label}", load_if_exists=True,
                                            directions=["minimize"] * len(s.objectives))
                slot = _Slot(c, s, study, distributions)
                slot.asked = len(study.get_trials(deepcopy=False))
                slot.uncounted = sum(1 for (wc, ws, _), r in written.items()
                                     if wc == c and ws == s.label and r["status"] in UNCOUNTED)
                beyond = [n for (wc, ws, n) in written if wc == c and ws == s.label and n >= slot.asked]
                if beyond:
                    raise TuneError(f"trials.csv holds trial {beyond[0]} of {c} under {s.label}, which the Optuna "
                                    f"journal ({JOURNAL}) does not: the journal was lost or cut; choose another --out "
                                    "folder")
                self.slots.append(slot)
        self.written = written
        self.parallel = False

    # ------------------------------------------------------------------ rows
    def _row(self, p: _Pending, status: str, message: str, values: Mapping[str, float | None],
             rows: list[dict[str, Any]]) -> dict[str, Any]:
        row: dict[str, Any] = {"controller": p.controller, "search": p.search, "trial": p.number, **p.params,
                               "status": status, "message": message,
                               "feasible": self.tune.feasible(status, values), **values}
        for scenario, r in zip(self.tune.train.scenarios, rows):
            row.update({f"{scenario}:{m}": r.get(m) for m in METRIC_NAMES})
        row["wall_s"] = sum(float(r.get("wall_s") or 0.0) for r in rows) if rows else 0.0
        return row

    def _write(self, row: dict[str, Any]) -> None:
        if self.table is not None:
            self.table.append(row)
        self.rows.append(row)

    @staticmethod
    def _told(search: Search, status: str, values: Mapping[str, float | None]) -> dict[str, Any] | None:
        """What Optuna is told of a trial: ``values`` (its objectives) and ``constraints`` (label -> value,
        feasible when <= 0); None for FAIL (a failed trial, or one that ended without a defined value)."""
        if status in INFEASIBLE:
            inf = float("inf")
            return {"values": [inf] * len(search.objectives),
                    "constraints": {status: inf, **{c.label: inf for c in search.constraints}}}
        needed = [values.get(o.label) for o in search.objectives] + \
                 [values.get(c.objective.label) for c in search.constraints]
        if status != "ok" or any(v is None or not np.isfinite(v) for v in needed):
            return None
        return {"values": [float(values[o.label] or 0.0) for o in search.objectives],
                "constraints": {c.label: float(values[c.objective.label] or 0.0) - c.max for c in search.constraints}}

    def _tell(self, slot: _Slot, trial: Any, status: str, values: Mapping[str, float | None]) -> None:
        """Tell ``trial`` (an :class:`optuna.trial.Trial`) its constraints and objectives, or FAIL."""
        optuna = optuna_module()
        told = self._told(slot.search, status, values)
        if told is None:
            slot.study.tell(trial, state=optuna.trial.TrialState.FAIL)
            return
        with warnings.catch_warnings():  # a trial evaluated again may hold its constraints already
            warnings.simplefilter("ignore")
            for label, value in told["constraints"].items():
                trial.set_constraint(label, value)
        slot.study.tell(trial, told["values"])

    # ------------------------------------------------------------------ trials
    def table1(self) -> list[_Pending]:
        """Each law's Table 1 point not yet in trials.csv."""
        out = []
        for c in self.tune.controllers:
            if (c, TABLE1, 0) in self.written:
                continue
            runs = self.tune.table1_runs(c)
            defaults = _flat_controller(runs[0].spec)
            params = {p.name: defaults[p.name] for p in self.tune.spaces[c]}
            out.append(_Pending(c, TABLE1, 0, params, runs))
        return out

    def unfinished(self) -> list[_Pending]:
        """The trials a previous tune asked but never told: told from their line, or to evaluate again."""
        optuna = optuna_module()
        out = []
        for slot in self.slots:
            for ft in slot.study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.RUNNING,)):
                line = self.written.get((slot.controller, slot.search.label, ft.number))
                if line is not None:
                    values = {o.label: _value(line.get(o.label)) for o in self.tune.measured}
                    self._tell(slot, optuna.trial.Trial(slot.study, ft._trial_id), str(line["status"]), values)
                elif set(ft.params) != set(slot.distributions):  # killed while its parameters were drawn
                    p = _Pending(slot.controller, slot.search.label, ft.number, dict(ft.params), [], slot)
                    self._write(self._row(p, "interrupted", "killed while its parameters were drawn: not evaluated "
                                          "and not counted against the budget", {}, []))
                    slot.uncounted += 1
                    slot.study.tell(ft.number, state=optuna.trial.TrialState.FAIL)
                else:
                    trial = optuna.trial.Trial(slot.study, ft._trial_id)  # the handle set_constraint needs
                    again = self._start(slot, trial, ft.number, dict(ft.params))
                    if again is not None:
                        out.append(again)
        return out

    def ask(self) -> _Pending | None:
        """A new trial of the open search that has asked the fewest (None when every budget is spent)."""
        while True:
            open_slots = [s for s in self.slots if s.open()]
            if not open_slots:
                return None
            slot = min(open_slots, key=lambda s: s.counted)
            slot.study.sampler = sampler_for(slot.search, slot.asked, self.parallel)
            with deferred_sigint():  # a trial is asked with all its parameters, or not at all
                trial = slot.study.ask(slot.distributions)
                slot.asked += 1
            p = self._start(slot, trial, trial.number, dict(trial.params))
            if p is not None:
                return p

    def _start(self, slot: _Slot, trial: Any, number: int, params: dict[str, Any]) -> _Pending | None:
        """The pending trial of ``params``; None if the law refuses them (recorded and told at once)."""
        from ..errors import ConfigError

        try:
            runs = self.tune.trial_runs(slot.controller, params)
        except ConfigError as exc:
            p = _Pending(slot.controller, slot.search.label, number, params, [], slot)
            with deferred_sigint():  # written and told
                self._write(self._row(p, "refused", f"the law refuses these parameters: {exc}", {}, []))
                slot.uncounted += 1
                self._tell(slot, trial, "refused", {})
            return None
        return _Pending(slot.controller, slot.search.label, number, params, runs, slot, trial)

    def finish(self, p: _Pending) -> dict[str, Any]:
        """Write a trial whose runs are back, then tell it (so that a told trial always has its line)."""
        rows = [r for r in p.rows if r is not None]
        status, message = trial_status(rows)
        values = self.tune.trial_values(rows)
        row = self._row(p, status, message, values, rows)
        with deferred_sigint():  # written and told
            self._write(row)
            if p.slot is not None:
                self._tell(p.slot, p.trial, status, values)
        return row

    def remaining(self) -> int:
        return sum(max(0, s.search.trials - s.counted) for s in self.slots)

    # ------------------------------------------------------------------ the loop
    def run(self, client: Any, fmu_dir: str | Path, progress: _Progress) -> None:
        """Evaluate the Table 1 points, the unfinished trials, then new ones until every budget is spent."""
        from dask.distributed import as_completed

        tasks = RunTasks(client, fmu_dir, keep_series=False)
        queue = as_completed()
        futures: dict[Any, tuple[_Pending, int]] = {}
        in_flight: list[_Pending] = []
        order = itertools.count()

        def submit(p: _Pending) -> None:
            p.rows = [None] * len(p.runs)
            in_flight.append(p)
            for k, run in enumerate(p.runs):
                future = tasks.submit(run, priority=-next(order))  # run in the order submitted
                futures[future] = (p, k)
                queue.add(future)

        def fill() -> None:
            limit = max(1, sum(client.nthreads().values()))
            self.parallel = limit > 1
            while len(in_flight) < limit:
                p = self.ask()
                if p is None:
                    return
                submit(p)

        try:
            for p in self.table1() + self.unfinished():
                submit(p)
            fill()
            for future in queue:
                p, k = futures.pop(future)
                outcome = tasks.outcome(future, p.runs[k])
                p.rows[k] = outcome["row"]
                self.runs_done += 1
                if "loop_s" in outcome["timing"]:
                    self.loop_s.append(outcome["timing"]["loop_s"])
                if all(r is not None for r in p.rows):
                    in_flight.remove(p)
                    row = self.finish(p)
                    progress.update(row["status"])
                    fill()
        finally:
            client.cancel(list(futures), force=True)


@contextlib.contextmanager
def deferred_sigint() -> Iterator[None]:
    """Hold SIGINT back while the block runs (in the main thread), then raise KeyboardInterrupt if it came."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught: list[int] = []
    previous = signal.signal(signal.SIGINT, lambda signum, frame: caught.append(signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
    if caught:
        raise KeyboardInterrupt


def _flat_controller(spec: Any) -> dict[str, Any]:
    from fmu_support.paramspec import flat_dict

    return {f"controller.{k}": v for k, v in flat_dict(spec.controller_params).items()}


def _value(v: Any) -> float | None:
    return None if v is None or (isinstance(v, float) and np.isnan(v)) else float(v)


@contextlib.contextmanager
def _folder_lock(out_dir: Path) -> Iterator[None]:
    """Hold ``out_dir`` for this tune (flock): no other tune writes its journal and tables meanwhile."""
    import fcntl

    fd = os.open(out_dir / LOCK, os.O_CREAT | os.O_WRONLY, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise TuneError(f"--out {out_dir} is in use by another tune: wait for it, or choose another folder") \
                from None
        yield
    finally:
        os.close(fd)


def _storage(out_dir: Path | None, resume: bool) -> Any:
    """Optuna's JournalStorage in ``out_dir/optuna.journal`` (a last line cut short by a kill is dropped), or an
    in-memory storage without ``out_dir``."""
    optuna = optuna_module()
    if out_dir is None:
        return optuna.storages.InMemoryStorage()
    from optuna.storages.journal import JournalFileBackend, JournalFileOpenLock, JournalStorage

    path = out_dir / JOURNAL
    if path.exists() and path.stat().st_size and not resume:
        raise TuneError(f"{path} already holds a tune: pass --resume to continue it, or choose another --out folder")
    if path.exists():
        data = path.read_bytes()
        with open(path, "r+b") as f:
            f.truncate(data.rfind(b"\n") + 1)
    Path(f"{path}.lock").unlink(missing_ok=True)  # a lock left by a killed tune: this process holds the folder
    return JournalStorage(JournalFileBackend(str(path), lock_obj=JournalFileOpenLock(str(path))))


def _written(table: RunsCsv | None) -> dict[tuple, dict[str, Any]]:
    """The lines of ``trials.csv`` kept on resume, by (controller, search, trial)."""
    if table is None or table.kept == 0:
        return {}
    from ..results.csv_file import read_csv

    df = read_csv(table.path)
    return {(str(r["controller"]), str(r["search"]), int(r["trial"])): r for r in df.to_dict("records")}


def run_tune(tune: TuneSpec | str | Path, client: Any = None, out: str | Path | None = None, resume: bool = False,
             scheduler: str | None = None, workers: int | None = None, fmu_dir: str | None = None,
             seed: int | None = None, progress: bool = False, log: Callable[[str], None] | None = None) -> Any:
    """Tune every law of a tuning file; return its trials as a pandas DataFrame (the lines of ``trials.csv``).

    ``tune``: a tuning file or a loaded :class:`~master.studies.tune_spec.TuneSpec`. ``client``: a
    ``dask.distributed.Client`` (else ``scheduler``'s address, else a LocalCluster of ``workers``
    processes). ``out``: the results folder; None keeps the trials in memory (no validation, no
    report). ``resume``: continue the tune in ``out``. ``seed`` replaces the file's seeds. Raises
    TuneError for an invalid file, before any run.
    """
    from ..builder.fmus import build_all
    from ..builder.layout import fmu_folder
    from ..registry import get_controller
    from ..results.csv_file import read_csv
    from .tune_report import write_report

    if not isinstance(tune, TuneSpec):
        tune = load_tune(tune, fmu_dir, seed)
    elif fmu_dir:
        tune.fmu_dir = fmu_dir
    optuna = optuna_module()
    fmus = {"CablePlant"} | {get_controller(c).fmu for c in tune.controllers}
    version = tune.train.fmi_version
    out_dir = Path(out) if out is not None else None
    if out_dir is None:
        build_all(fmu_folder(tune.fmu_dir, version), names=fmus, log=log, fmi_version=version)
        return _tune(tune, None, resume, client, scheduler, workers, progress, log, optuna)[0]
    out_dir.mkdir(parents=True, exist_ok=True)
    with _folder_lock(out_dir):
        _same_tune(out_dir, tune, resume)
        build_all(fmu_folder(tune.fmu_dir, version), names=fmus, log=log, fmi_version=version)
        _, meta = _tune(tune, out_dir, resume, client, scheduler, workers, progress, log, optuna)
        df = read_csv(out_dir / "trials.csv")
        write_report(tune, out_dir, meta)
        write_json(out_dir / "tune.json", meta)  # with the fronts' hypervolumes
    return df


def write_json(path: Path, data: Mapping[str, Any]) -> None:
    atomic_write(path, lambda f: json.dump(strict_json(dict(data)), f, indent=2, default=str, allow_nan=False))


def _same_tune(out_dir: Path, tune: TuneSpec, resume: bool) -> None:
    """On resume, refuse a tuning file that differs from the one the tune in ``out_dir`` ran (budgets aside)."""
    try:
        before = json.loads((out_dir / "tune.json").read_text()).get("identity")
    except (OSError, ValueError):
        return
    now = json.loads(json.dumps(tune.identity()))
    if resume and before is not None and before != now:
        changed = [k for k in dict.fromkeys([*now, *before]) if now.get(k) != before.get(k)]
        raise TuneError(f"--out {out_dir} holds a tune of another file ({', '.join(changed)} differ): only trials, "
                        "[validate] and [report] may change on --resume; choose another --out folder")


def _tune(tune: TuneSpec, out_dir: Path | None, resume: bool, client: Any, scheduler: str | None,
          workers: int | None, progress: bool, log: Callable[[str], None] | None,
          optuna: Any) -> tuple[Any, dict[str, Any]]:
    import pandas as pd

    from ..builder.layout import fmu_folder

    storage = _storage(out_dir, resume)
    table = RunsCsv(out_dir / "trials.csv", trial_columns(tune), resume, kind="tune") if out_dir else None
    if out_dir is not None:
        write_units(out_dir / "trials.csv", trial_units(tune))
    written = _written(table)
    tuner = Tuner(tune, storage, table, written)
    fmus = {"CablePlant"} | {p.spec.controller_spec.fmu for p in tune.train.runs()}
    meta: dict[str, Any] = {
        "tune_file": tune.path, "tune": tune.text, "identity": tune.identity(),
        "controllers": tune.controllers, "searches": [s.to_dict() for s in tune.searches],
        "seeds": sorted({s.seed for s in tune.searches}),
        "budget": {"trials_per_controller_and_search": {s.label: s.trials for s in tune.searches},
                   "trials_total": sum(s.trials for s in tune.searches) * len(tune.controllers),
                   "training_runs_per_trial": len(tune.train.scenarios)},
        "fmi_version": tune.train.fmi_version, "versions": {**versions(), "optuna": optuna.__version__},
        "fmus": {n: sha for n, (sha, _) in fmu_payloads(fmu_folder(tune.fmu_dir, tune.train.fmi_version),
                                                         fmus).items()} if out_dir else {},
        "status": "running", "trials_kept": len(written)}
    previous: dict[str, Any] = {}
    if out_dir is not None and resume:
        with contextlib.suppress(OSError, ValueError):
            previous = json.loads((out_dir / "tune.json").read_text())
    meta["sessions"] = list(previous.get("sessions", []))

    def write_meta() -> None:
        if out_dir is not None:
            write_json(out_dir / "tune.json", meta)

    t0 = time.perf_counter()
    todo = tuner.remaining() + sum(1 for c in tune.controllers if (c, TABLE1, 0) not in written)
    bar = _Progress(todo, progress)
    try:
        if log:
            log(f"{len(tune.controllers)} law(s) x {len(tune.searches)} search(es), {len(written)} trials already in "
                f"trials.csv, {todo} to run")
        with open_client(client, scheduler, workers, log) as (c, info):
            meta["cluster"] = info
            write_meta()
            tuner.run(c, tune.fmu_dir, bar)
            t_trials = time.perf_counter() - t0
            if out_dir is not None and tune.validation is not None:
                validate(tune, out_dir, c, log)
        meta["status"] = "finished"
    except KeyboardInterrupt:
        meta["status"] = "interrupted"
        raise
    finally:
        bar.close()
        wall = time.perf_counter() - t0
        if table is not None:
            table.close()
        done = len(tuner.rows)
        session = {"wall_s": wall, "trials_done": done, "training_runs": tuner.runs_done,
                   "trials_per_minute": 60.0 * done / wall if wall > 0 else None,
                   "loop_s_sum": sum(tuner.loop_s), "status": meta["status"]}
        if "t_trials" in locals():
            session["trials_wall_s"] = t_trials
        meta["timing"] = session
        meta["sessions"].append(session)
        write_meta()
    return pd.DataFrame(tuner.rows, columns=trial_columns(tune)), meta


def validate(tune: TuneSpec, out_dir: Path, client: Any,
             log: Callable[[str], None] | None = None) -> None:
    """Run the validation of the chosen trials (:func:`master.studies.tune_fronts.validated`) that
    ``validation.csv`` does not hold yet, appending each run as it finishes."""
    from ..results.csv_file import read_csv
    from .tune_fronts import validated

    trials = read_csv(out_dir / "trials.csv")
    # validation.csv holds what the trials of trials.csv gave: its lines are kept whether the tune resumes or not
    table = RunsCsv(out_dir / "validation.csv", validation_columns(tune), True, kind="tune")
    write_units(out_dir / "validation.csv", validation_units(tune))
    planned: list[PlannedRun] = []
    names: dict[str, dict[str, Any]] = {}
    for t in validated(tune, trials):
        params = {p.name: t[p.name] for p in tune.spaces[t["controller"]]}
        for plant, run in tune.validation_runs(t["controller"], params):
            if run.run_id in table.done or run.run_id in names:
                continue
            names[run.run_id] = {"search": t["search"], "trial": int(t["trial"]), "plant": plant}
            planned.append(run)
    if log:
        log(f"validation: {len(planned)} runs to go ({len(table.done)} in validation.csv)")

    def on_done(run: PlannedRun, outcome: dict[str, Any]) -> None:
        row = outcome["row"]
        table.append({**row, **names[run.run_id], "sample": run.sample,
                      **{o.label: o.of_run(row) for o in tune.measured}})

    try:
        execute(planned, client, tune.fmu_dir, False, on_done)
    finally:
        table.close()
