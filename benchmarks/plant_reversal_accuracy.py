"""Plant accuracy across Coulomb-friction reversals and stick phases, and its cost.

Runs the 5 s open-loop friction-reversal case of tests/plant/test_plant_dynamics.py
(the paper's initial state, half gravity torque plus sinusoids, tau held per 1 ms
step) with the event-resolving stick-slip reference defined there, and prints, per
n_substeps: the max |q error| over the run, the observed order between successive
sub-step counts, the largest |dq| of a link while the reference holds it stuck, and
the cost of one CablePlant.step. The same for a smooth stretch (the paper's initial
state, 30 ms without reversal) shows the 4th order for comparison.

    python benchmarks/plant_reversal_accuracy.py [--seconds 5] [--max-n 256]
"""
from __future__ import annotations

import argparse
import dataclasses
import importlib.util
import math
import pathlib
import sys
import time

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from plant_fmu import CablePlant, PlantParams  # noqa: E402

_spec = importlib.util.spec_from_file_location("_plant_dynamics_tests", ROOT / "tests" / "plant" / "test_plant_dynamics.py")
T = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(T)


def cost_per_step(params: PlantParams, n: int, taus, repeat: int = 3) -> float:
    """Best-of-repeat wall time of one CablePlant.step (seconds)."""
    best = math.inf
    for _ in range(repeat):
        plant = CablePlant(dataclasses.replace(params, n_substeps=n))
        t0 = time.perf_counter()
        for k, (t1, t2) in enumerate(taus):
            plant.step(k * T.H, T.H, t1, t2)
        best = min(best, (time.perf_counter() - t0) / len(taus))
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=5.0, help="length of the reversal run (s)")
    ap.add_argument("--max-n", type=int, default=256, help="largest n_substeps (powers of 2 from 1)")
    args = ap.parse_args()
    p = PlantParams()
    n_steps = int(round(args.seconds / T.H))
    taus = T.reversal_profile(p, n_steps)
    x0 = T.initial_state(p)

    t0 = time.perf_counter()
    ref = T.StickSlipReference(p)
    X, modes = ref.run(x0, taus)
    t_ref = time.perf_counter() - t0
    rev = [T._direction_changes(modes[:, i]) for i in range(2)]
    stuck = [int((modes[:, i] == 0).sum()) for i in range(2)]
    print(f"reference: {len(ref.events)} friction events in {args.seconds:g} s, direction changes {rev}, "
          f"1 ms steps stuck {stuck}; max Coulomb-law violation {ref.max_violation:.1e}; built in {t_ref:.2f} s")
    for t, i, what, m in ref.events[:8]:
        print(f"   t = {t:.6f} s  joint {i + 1} {what:7s} -> modes {m}")
    if len(ref.events) > 8:
        print(f"   ... ({len(ref.events) - 8} more)")

    minv = T.inv_mass_diag_max(p)
    ns = [2 ** k for k in range(int(math.log2(args.max_n)) + 1)]
    print("\nfriction reversals: error of the plant against the event-resolving reference")
    print(f"{'n_substeps':>10} {'max|q1 err|':>12} {'max|q2 err|':>12} {'max|q err|':>11} {'order':>6} "
          f"{'t of max':>9} {'|dq1| stuck':>12} {'|dq2| stuck':>12} {'/F_c dt Minv':>12} {'us/step':>8}")
    prev = None
    for n in ns:
        Y = T.run_plant(p, x0, taus, n)
        e = np.abs(Y[:, :2] - X[:, :2])
        emax = e.max()
        order = math.log2(prev / emax) if prev else float("nan")
        prev = emax
        t_max = e.max(axis=1).argmax() * T.H
        dq_st = []
        for i in range(2):
            st = modes[:, i] == 0
            core = st & np.roll(st, 1) & np.roll(st, -1) & np.roll(st, 2) & np.roll(st, -2)
            dq_st.append(np.abs(Y[core, 2 + i]).max() if core.any() else 0.0)
        ratio = max(dq_st[i] / (p.F_c[i] * T.H / n * minv[i]) for i in range(2))
        cost = cost_per_step(p, n, taus[:1000])
        print(f"{n:>10d} {e[:, 0].max():>12.3e} {e[:, 1].max():>12.3e} {emax:>11.3e} {order:>6.2f} "
              f"{t_max:>9.3f} {dq_st[0]:>12.2e} {dq_st[1]:>12.2e} {ratio:>12.2f} {cost * 1e6:>8.1f}")

    print("\nsmooth stretch for comparison (paper's initial state, 30 ms, tau = 0, no reversal)")
    xs, ts = T.SMOOTH_CASES["paper_initial_state"]
    R, _, _ = T.smooth_reference(p, xs, ts)
    prev = None
    print(f"{'n_substeps':>10} {'max|q err|':>11} {'order':>6}")
    for n in ns[:6]:
        emax = np.abs(T.run_plant(p, xs, ts, n)[:, :2] - R[:, :2]).max()
        order = math.log2(prev / emax) if prev else float("nan")
        prev = emax
        print(f"{n:>10d} {emax:>11.3e} {order:>6.2f}")


if __name__ == "__main__":
    main()
