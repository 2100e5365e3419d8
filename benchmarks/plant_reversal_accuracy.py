"""Plant accuracy across Coulomb-friction reversals and stick phases, and its cost.

Runs the 5 s open-loop friction-reversal case of tests/plant_fmu (the paper's initial
state, half gravity torque plus sinusoids, tau held per 1 ms step) against the
event-resolving stick-slip reference of tests/oracles/plant.py, and prints, per
n_substeps:

* the max |q error| over the run and the observed order between successive
  sub-step counts; the max error is in the violent smooth start (the 1745 N.m
  initial spring torque), so the same is printed for the plant restarted from the
  reference state at t = 0.1 s, which isolates the reversals and stick phases;
* the largest |dq| of a link while the reference holds it stuck (0 means exact),
  and the number of 1 ms steps whose friction modes differ from the reference's;
* the plant's friction events and the average cost of one CablePlantModel.step.

Then the cost per step by kind (smooth, with a stuck joint, with a stop or
release), and the sticking behaviour at rest under gravity with the default
friction (with and without the 1 N.m disturbance). A smooth stretch (the paper's
initial state, 30 ms without reversal) shows the 4th order for comparison.

    python benchmarks/plant_reversal_accuracy.py [--seconds 5] [--max-n 256]
"""
from __future__ import annotations

import argparse
import dataclasses
import math
import pathlib
import sys
import time
from collections.abc import Sequence

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))  # the project root, for tests.oracles

from plant_fmu import CablePlantModel, PlantParams  # noqa: E402
from tests.oracles.plant import H, StickSlipReference, smooth_reference  # noqa: E402
from tests.plant_fmu import cases  # noqa: E402


def cost_per_step(params: PlantParams, n: int, taus: Sequence[tuple[float, float]], repeat: int = 3) -> float:
    """Best-of-repeat wall time of one CablePlantModel.step (seconds)."""
    best = math.inf
    for _ in range(repeat):
        plant = CablePlantModel(dataclasses.replace(params, n_substeps=n))
        t0 = time.perf_counter()
        for k, (t1, t2) in enumerate(taus):
            plant.step(k * H, H, t1, t2)
        best = min(best, (time.perf_counter() - t0) / len(taus))
    return best


def cost_by_kind(params: PlantParams, taus: Sequence[tuple[float, float]],
                 repeat: int = 5) -> dict[str, tuple[float, int]]:
    """Median wall time of one step by kind: smooth, a joint stuck (no event), a stop/release.

    The kind of a step comes from the plant's friction_stats counters; each step's
    time is the minimum over ``repeat`` runs (the runs are deterministic).
    """
    times = np.full(len(taus), math.inf)
    kinds = np.zeros(len(taus), dtype=int)
    perf = time.perf_counter
    for r in range(repeat):
        plant = CablePlantModel(params)
        step = plant.step
        for k, (t1, t2) in enumerate(taus):
            before = plant.friction_stats
            t0 = perf()
            step(k * H, H, t1, t2)
            dt = perf() - t0
            if dt < times[k]:
                times[k] = dt
            if r == 0:
                after = plant.friction_stats
                events = after["stops"] + after["releases"] > before["stops"] + before["releases"]
                kinds[k] = 2 if events else (1 if after["event_path_substeps"] > before["event_path_substeps"] else 0)
    out = {}
    for code, name in enumerate(("smooth", "stuck joint, no event", "stop or release")):
        sel = times[kinds == code]
        out[name] = (float(np.median(sel)) if len(sel) else math.nan, int(len(sel)))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=5.0, help="length of the reversal run (s)")
    ap.add_argument("--max-n", type=int, default=256, help="largest n_substeps (powers of 2 from 1)")
    args = ap.parse_args()
    p = PlantParams()
    n_steps = int(round(args.seconds / H))
    taus = cases.reversal_profile(p, n_steps)
    x0 = cases.initial_state(p)

    t0 = time.perf_counter()
    ref = StickSlipReference(p)
    X, modes = ref.run(x0, taus)
    t_ref = time.perf_counter() - t0
    rev = [cases.direction_changes(modes[:, i]) for i in range(2)]
    stuck = [int((modes[:, i] == 0).sum()) for i in range(2)]
    print(f"reference: {len(ref.events)} friction events in {args.seconds:g} s, direction changes {rev}, "
          f"1 ms steps stuck {stuck}; max Coulomb-law violation {ref.max_violation:.1e}; built in {t_ref:.2f} s")
    for t, i, what, m in ref.events[:8]:
        print(f"   t = {t:.6f} s  joint {i + 1} {what:7s} -> modes {m}")
    if len(ref.events) > 8:
        print(f"   ... ({len(ref.events) - 8} more)")

    ns = [2 ** k for k in range(int(math.log2(args.max_n)) + 1)]
    k0 = cases.RESTART_STEP
    print("\nfriction reversals: error of the plant against the event-resolving reference")
    print(f"{'n_substeps':>10} {'max|q1 err|':>12} {'max|q2 err|':>12} {'max|q err|':>11} {'order':>6} "
          f"{'t of max':>9} {'from 0.1 s':>11} {'order':>6} {'|dq| stuck':>11} {'mode diff':>9} "
          f"{'stops':>6} {'releases':>8} {'fallbacks':>9} {'us/step':>8}")
    prev = prev_r = None
    for n in ns:
        pn = dataclasses.replace(p, n_substeps=n)
        plant = CablePlantModel(pn)
        states, plant_modes = [list(plant.state)], []
        for k, (t1, t2) in enumerate(taus):
            plant.step(k * H, H, t1, t2)
            states.append(plant.state)
            plant_modes.append(plant.friction_modes((k + 1) * H))
        Y, M = np.array(states), np.array(plant_modes)
        st = dict(plant.friction_stats)
        e = np.abs(Y[:, :2] - X[:, :2])
        emax = e.max()
        order = math.log2(prev / emax) if prev else float("nan")
        prev = emax
        t_max = e.max(axis=1).argmax() * H
        # restarted from the reference state at t_k0
        Yr = cases.run_plant(pn, X[k0], [(a, b) for a, b in taus[k0:]], k_offset=k0)
        er = np.abs(Yr[:, :2] - X[k0:, :2]).max()
        order_r = math.log2(prev_r / er) if prev_r else float("nan")
        prev_r = er
        dq_st = max((np.abs(Y[modes[:, i] == 0, 2 + i]).max() if (modes[:, i] == 0).any() else 0.0) for i in range(2))
        mode_diff = int((M != modes[1:]).any(axis=1).sum())
        cost = cost_per_step(p, n, taus[:1000])
        print(f"{n:>10d} {e[:, 0].max():>12.3e} {e[:, 1].max():>12.3e} {emax:>11.3e} {order:>6.2f} "
              f"{t_max:>9.3f} {er:>11.3e} {order_r:>6.2f} {dq_st:>11.1e} {mode_diff:>9d} "
              f"{st['stops']:>6d} {st['releases']:>8d} {st['fallbacks']:>9d} {cost * 1e6:>8.1f}")

    print(f"\ncost per step by kind, n_substeps = {p.n_substeps} (median over the {n_steps} steps of the run)")
    for name, (c, cnt) in cost_by_kind(p, taus).items():
        print(f"  {name:24s} {c * 1e6:6.1f} us  ({cnt} steps)")

    print("\nat rest under gravity, default friction (F_c = 5 N.m), q = (0.3, -0.4) rad, 1 s")
    for amp in (0.0, 1.0):
        pa = PlantParams(tau_d_amplitude=amp)
        xe, g = cases.equilibrium(pa)
        for n in (1, p.n_substeps, 16):
            Y = cases.run_plant(pa, xe, [g] * 1000, n)
            dq = np.abs(Y[:, 2:4]).max()
            creep = np.abs(Y[:, :2] - np.array(xe[:2])).max()
            print(f"  tau_d amplitude {amp:3.1f} N.m, n_substeps={n:2d}: max |dq| = {dq:.1e} rad/s, "
                  f"max |q - q*| = {creep:.1e} rad")

    print("\nsmooth stretch for comparison (paper's initial state, 30 ms, tau = 0, no reversal)")
    xs, ts = cases.SMOOTH_CASES["paper_initial_state"]
    R, _, _ = smooth_reference(p, xs, ts)
    prev = None
    print(f"{'n_substeps':>10} {'max|q err|':>11} {'order':>6}")
    for n in ns[:6]:
        emax = np.abs(cases.run_plant(p, xs, ts, n)[:, :2] - R[:, :2]).max()
        order = math.log2(prev / emax) if prev else float("nan")
        prev = emax
        print(f"{n:>10d} {emax:>11.3e} {order:>6.2f}")


if __name__ == "__main__":
    main()
