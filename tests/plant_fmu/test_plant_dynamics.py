"""Dynamics and integrator of the plant (plant_fmu.dynamics, paper eqs. 1-3 and 29-32).

What is checked, and against what (the references are in tests/oracles/plant.py):

* the fast form (``CablePlantModel.step``) against plain RK4 on the readable form
  ``CablePlantModel.derivatives`` (same sub-steps), on every step where no velocity
  comes near zero, and ``derivatives`` against the paper's equations typed in again;
* accuracy against scipy's DOP853 (rtol 1e-12), communication interval by interval
  (h = 1 ms, torque held), on stretches without a velocity reversal: 4th order, and
  below 1e-8 rad at the default ``n_substeps`` (the paper's initial state, with its
  1745 N.m initial spring torque, README decision 7, is one of the stretches);
* across Coulomb-friction reversals and stick phases (README decision 9) against the
  event-resolving stick-slip (Filippov/Karnopp) reference: the plant resolves stops
  and releases inside its sub-steps, so it is 4th order there too, its friction
  modes equal the reference's at every step end, and a stuck link has an exact zero
  velocity and a constant position;
* sticking: static equilibrium under gravity with the default friction and a
  disturbance below F_c holds exactly; release when the torque exceeds F_c, a
  release caused by the other link's acceleration (coupling through M), both
  links at zero velocity with one above its static limit;
* energy conservation without dissipation, with the physical Coriolis term, and the
  lack of it with the paper's printed second row (README decision 1);
* static equilibrium against gravity, parameter validation, and the structure of
  M(q) and C(q, dq).

``python -m pytest tests/plant_fmu -s`` prints the measured numbers.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from fmu_support.paramspec import ParameterError, flatten, replace_flat
from plant_fmu import CablePlantModel, PlantParams
from tests.oracles.plant import H, StickSlipReference, gravity, model_rhs, plain_rk4, smooth_reference
from tests.plant_fmu.cases import (
    RESTART_STEP,
    SMOOTH_CASES,
    direction_changes,
    equilibrium,
    initial_state,
    reversal_profile,
    run_plant,
    run_plant_modes,
)

DEFAULT_N = PlantParams().n_substeps


# --------------------------------------------------------------------------- helpers
def gravity_potential(p: PlantParams, q1: float, q2: float) -> float:
    """V(q) with dV/dq = G(q): l1 (m1 + m2) g sin(q1) + l2 m2 g sin(q1 + q2)."""
    return p.l1 * (p.m1 + p.m2) * p.g * math.sin(q1) + p.l2 * p.m2 * p.g * math.sin(q1 + q2)


def mass_matrix_np(plant: CablePlantModel, q2: float) -> np.ndarray:
    m11, m12, m22 = plant.mass_matrix(q2)
    return np.array([[m11, m12], [m12, m22]])


# ------------------------------------------------------- fast form vs plain RK4
@pytest.mark.parametrize("n", [1, DEFAULT_N, 7])
def test_smooth_steps_are_plain_rk4_on_derivatives(n):
    # 1.5 s of the friction-reversal profile from the paper's initial state: the
    # violent start, reversals and stuck links. Every step on which the plant took
    # no friction-event path (no stage or end velocity of a sub-step at or across
    # zero) must be one plain RK4 step on derivatives(), the smooth model, from the
    # same state. Not bit for bit: the fast form groups the constants differently,
    # multiplies by 1/J where derivatives() divides by J, and reuses the disturbance
    # at a sub-step's end, (t + j dt) + dt, as the next sub-step's start,
    # t + (j + 1) dt; all differ in the last bits only.
    params = dataclasses.replace(PlantParams(), n_substeps=n)
    taus = reversal_profile(params, 1500)
    plant = CablePlantModel(params)
    worst, smooth = 0.0, 0
    for k, (t1, t2) in enumerate(taus):
        x = list(plant.state)
        before = plant.friction_stats["event_path_substeps"]
        plant.step(k * H, H, t1, t2)
        if plant.friction_stats["event_path_substeps"] == before:
            smooth += 1
            x_plain = plain_rk4(plant.derivatives, k * H, H, x, n, t1, t2)
            worst = max(worst, max(abs(a - b) / max(1.0, abs(b)) for a, b in zip(plant.state, x_plain)))
    print(f"\nfast form vs plain RK4 on derivatives, n_substeps={n}: {smooth} of {len(taus)} steps smooth, "
          f"max difference {worst:.2e} (relative, absolute below 1)")
    assert smooth > 0.6 * len(taus)  # the rest: ~420 steps with a stuck link, ~10 with an event
    assert worst < 1e-13


def test_outputs_acceleration_is_the_stick_slip_acceleration():
    """outputs() gives derivatives()'s ddq where both links move, the constrained one where one is at rest."""
    plant = CablePlantModel()
    p = plant.params
    ref = StickSlipReference(p)
    taus = reversal_profile(p, 300)
    at_zero = 0
    for k, (t1, t2) in enumerate(taus):
        plant.step(k * H, H, t1, t2)
        t = (k + 1) * H
        out = plant.outputs(t)
        x = plant.state
        assert out[:4] == x[:4] and out[6:10] == x[4:8]
        assert tuple(out[10:12]) == plant.joint_torque(x)
        modes = plant.friction_modes(t)
        if x[2] != 0.0 and x[3] != 0.0:
            assert modes == (int(np.sign(x[2])), int(np.sign(x[3])))
            dd = plant.derivatives(t, x, t1, t2)[2:4]
        else:  # a link at rest: the reference's constrained accelerations in the same modes
            at_zero += 1
            dd = ref.accelerations(t, x, modes)[:2]
            for i in range(2):
                if modes[i] == 0:  # stuck: exact zeros
                    assert x[2 + i] == 0.0 and out[4 + i] == 0.0
        for i in range(2):
            assert abs(out[4 + i] - dd[i]) <= 1e-11 * max(1.0, abs(dd[i]))
    assert at_zero > 100  # link 2 sticks from 0.11 s to 0.26 s


def test_model_rhs_matches_plant_derivatives():
    """The independent transcription of eqs. (1)-(3), (29)-(32) here equals the plant's."""
    rng = np.random.default_rng(1)
    p = PlantParams()
    plant = CablePlantModel(p)
    for _ in range(200):
        x = list(rng.uniform(-3.0, 3.0, 8))
        x[4:6] = [x[0] + rng.normal(0, 0.05), x[1] + rng.normal(0, 0.05)]
        t, t1, t2 = rng.uniform(0, 10), rng.normal(0, 50), rng.normal(0, 50)
        a = np.array(plant.derivatives(t, x, t1, t2))
        b = np.array(model_rhs(p, t, x, t1, t2))
        assert np.allclose(a, b, rtol=1e-12, atol=1e-9)


# ------------------------------------------------------------------ smooth accuracy
@pytest.mark.parametrize("case", list(SMOOTH_CASES))
def test_fourth_order_against_dop853_without_reversal(case):
    p = PlantParams()
    x0, taus = SMOOTH_CASES[case]
    ref, dq_lo, dq_hi = smooth_reference(p, x0, taus)  # asserts: no dq_i changes sign
    # The reference is converged: a looser tolerance changes it by ~1e-13 rad.
    ref_loose, _, _ = smooth_reference(p, x0, taus, rtol=1e-10, atol=1e-12)
    floor = np.abs(ref_loose[:, :2] - ref[:, :2]).max()
    assert floor < 1e-11
    ns = [1, 2, 4, 8, 16]
    errs = [np.abs(run_plant(p, x0, taus, n)[:, :2] - ref[:, :2]).max() for n in ns]
    # no velocity comes near zero: the plant never leaves its smooth sub-steps
    assert run_plant_modes(p, x0, taus)[2].friction_stats["event_path_substeps"] == 0
    print(f"\nsmooth stretch {case} ({len(taus)} ms, dq in [{dq_lo.min():.3g}, {dq_hi.max():.3g}] rad/s, "
          f"reference floor {floor:.1e}):")
    orders = []
    for i, (n, e) in enumerate(zip(ns, errs)):
        order = math.log2(errs[i - 1] / e) if i else float("nan")
        print(f"  n_substeps={n:3d}  max |q error| = {e:.3e} rad  observed order {order:.2f}")
        if i and e > 100.0 * max(floor, 1e-13):  # above round-off and reference error
            orders.append(order)
    assert len(orders) >= 2
    assert all(3.5 < o < 4.5 for o in orders), orders
    assert errs[ns.index(DEFAULT_N)] < 1e-8


# ----------------------------------------------------------- friction reversals
REVERSAL_NS = (1, 2, 4, 8, 16)


@pytest.fixture(scope="module")
def reversal_runs():
    p = PlantParams()
    taus = reversal_profile(p)
    x0 = initial_state(p)
    ref = StickSlipReference(p)
    X, modes = ref.run(x0, taus)
    runs, plant_modes, stats, restarts = {}, {}, {}, {}
    for n in REVERSAL_NS:
        runs[n], plant_modes[n], plant = run_plant_modes(p, x0, taus, n)
        stats[n] = dict(plant.friction_stats)
        # restarted from the reference state: the error made across the events themselves
        restarts[n] = run_plant(p, X[RESTART_STEP], taus[RESTART_STEP:], n, k_offset=RESTART_STEP)
    return p, taus, ref, X, modes, dict(runs=runs, modes=plant_modes, stats=stats, restarts=restarts)


def test_reversal_reference_is_sound(reversal_runs):
    p, taus, ref, X, modes, _ = reversal_runs
    # Coulomb's law held at every mode decision (stuck: |f| <= F_c; slip: sign ok).
    assert ref.max_violation <= 1e-9
    # Several reversals of both links, and stick phases (the hard cases).
    rev = [direction_changes(modes[:, i]) for i in range(2)]
    stuck = [int((modes[:, i] == 0).sum()) for i in range(2)]
    print(f"\nreversal profile: {len(ref.events)} friction events, direction changes {rev}, "
          f"steps stuck {stuck} of {len(taus)}")
    assert min(rev) >= 3
    assert stuck[1] > 100
    # Stuck means exactly zero velocity and constant position in the reference.
    for i in range(2):
        assert np.all(X[modes[:, i] == 0, 2 + i] == 0.0)
    # The reference is converged (a tolerance 100x looser moves it by ~1e-13 rad).
    X_loose, _ = StickSlipReference(p, rtol=1e-9, atol=1e-11).run(initial_state(p), taus[:1500])
    assert np.abs(X_loose[:, :2] - X[:1501, :2]).max() < 1e-10


# Max |q error| over the 5 s reversal run, measured (the plant resolves stops and
# releases inside its sub-steps):
#   n_substeps       1        2        4        8        16
#   from t = 0     2.71e-6  1.54e-7  9.16e-9  5.58e-10 3.45e-11 rad  (order 4.1, 4.1, 4.0, 4.0)
#   from t = 0.1 s 1.61e-8  2.03e-9  9.10e-11 3.96e-12 8.0e-13  rad  (order 3.0, 4.5, 4.5, floor)
# The first row's maximum is in the smooth violent start (t = 5 ms, the 1745 N.m
# initial spring torque: the same numbers as the smooth stretch below); the second
# row restarts the plant from the reference state at t = 0.1 s, so it is made of the
# 28 stops and releases and the slower motion between them. Fixed-step RK4 with
# sign(dq) in every stage gives 3.4e-3, 1.7e-3, 9.0e-4, 3.9e-4, 2.7e-4 rad, first
# order. Bounds: 1.4x the measurements at the default.
REVERSAL_ERROR_BOUND_DEFAULT = 1.3e-8
RESTART_ERROR_BOUND_DEFAULT = 1.3e-10


def test_accuracy_across_friction_reversals(reversal_runs):
    p, taus, ref, X, modes, r = reversal_runs
    ns = list(REVERSAL_NS)
    print("\nfriction reversals, 5 s open loop from the paper's initial state (event-resolving reference):")
    table = {}
    for name, runs, X_ref in (("from t = 0", r["runs"], X), (f"from t = {RESTART_STEP * H:g} s", r["restarts"],
                                                             X[RESTART_STEP:])):
        errs = [np.abs(runs[n][:, :2] - X_ref[:, :2]).max(axis=0) for n in ns]
        total = [e.max() for e in errs]
        table[name] = total
        for i, (n, e) in enumerate(zip(ns, errs)):
            order = math.log2(total[i - 1] / total[i]) if i else float("nan")
            st = r["stats"][n]
            print(f"  {name:14s} n_substeps={n:3d}  max |q1 err| = {e[0]:.3e}  max |q2 err| = {e[1]:.3e} rad  "
                  f"observed order {order:.2f}  (plant: {st['stops']} stops, {st['releases']} releases, "
                  f"{st['fallbacks']} fallbacks)")
    full, restart = table.values()
    orders = [math.log2(a / b) for a, b in zip(full, full[1:])]
    assert all(3.5 < o < 4.5 for o in orders), orders
    assert full[ns.index(DEFAULT_N)] < REVERSAL_ERROR_BOUND_DEFAULT
    # across the events alone: 4th order down to the reference's floor (~1e-12 rad)
    assert all(a > b for a, b in zip(restart[:4], restart[1:4]))
    assert math.log2(restart[0] / restart[2]) / 2.0 > 3.3
    assert restart[ns.index(DEFAULT_N)] < RESTART_ERROR_BOUND_DEFAULT
    # every event of the reference is resolved, none by the first-order fallback
    n_events = sum(1 for e in ref.events if e[0] > 0.0)
    for n in ns:
        st = r["stats"][n]
        assert st["stops"] + st["releases"] == n_events and st["fallbacks"] == 0, (n, st, n_events)


def test_stuck_link_velocity_exactly_zero_while_reference_sticks(reversal_runs):
    """The plant's friction modes are the reference's at every step end; stuck is dq = 0, q constant."""
    p, taus, ref, X, modes, r = reversal_runs
    print("\nplant while the reference link is stuck:")
    for n in REVERSAL_NS:
        Y, M = r["runs"][n], r["modes"][n]
        mismatch = int((M != modes).any(axis=1).sum())
        assert mismatch == 0, f"n_substeps={n}: friction modes differ from the reference at {mismatch} steps"
        for i in range(2):
            st = modes[:, i] == 0
            dq = np.abs(Y[st, 2 + i]).max()
            both = st[1:] & st[:-1]  # stuck at both ends of a step
            creep = np.abs(Y[1:][both, i] - Y[:-1][both, i]).max()
            print(f"  n_substeps={n:3d} joint {i + 1}: {int(st.sum())} steps stuck, max |dq| = {dq:.1e} rad/s, "
                  f"max |q change| over a stuck step = {creep:.1e} rad")
            assert dq == 0.0 and creep == 0.0


# ------------------------------------------------------------------- energy
ENERGY_PARAMS = PlantParams(F_v=(0.0, 0.0), F_c=(0.0, 0.0), k_d=(0.0, 0.0), D_m=(0.0, 0.0), tau_d_amplitude=0.0)


def _energy_cases():
    p = ENERGY_PARAMS
    q, dq = (0.3, -0.4), (1.5, -2.0)
    return {
        # fast links, relaxed springs: isolates the Coriolis/centrifugal terms
        "moving_arm": [q[0], q[1], dq[0], dq[1], q[0], q[1], dq[0], dq[1]],
        # the paper's initial state: 115 J of mostly spring energy, undamped 200-260 rad/s oscillation
        "paper_initial_state": initial_state(p),
    }


# Relative energy drift tolerances at the default n_substeps = 4 over 2 s, relative
# to the initial non-gravitational energy (kinetic + spring; the gravity potential
# has an arbitrary offset). Measured: moving_arm 7.7e-10, paper_initial_state 3.8e-6
# (RK4 dissipates energy at O(dt^4) per unit time; the paper's state rings the stiff
# springs at omega dt ~ 0.06). The tolerances are ~4x the measurements, leaving room
# for libm/platform differences while any wrong Coriolis term is >1000x above them.
ENERGY_TOL = {"moving_arm": 3e-9, "paper_initial_state": 1.5e-5}


def _rel_drift(energies, e_ref):
    return float(np.max(np.abs(np.asarray(energies) - energies[0])) / e_ref)


@pytest.mark.parametrize("case", list(_energy_cases()))
def test_energy_conserved_with_physical_coriolis_not_with_paper_term(case):
    p = ENERGY_PARAMS
    x0 = _energy_cases()[case]
    plant = CablePlantModel(p)
    plant.state = list(x0)
    e_scale = plant.energy(x0) - gravity_potential(p, x0[0], x0[1])  # kinetic + spring
    n_steps = 2000
    e_phys = [plant.energy()]
    for k in range(n_steps):
        plant.step(k * H, H, 0.0, 0.0)
        e_phys.append(plant.energy())
    # the paper's printed second row of eq. (30), same integrator, same sub-steps
    def paper_rhs(t, x, t1, t2):
        return model_rhs(p, t, x, t1, t2, coriolis="paper")

    x = list(x0)
    e_paper = [plant.energy(x)]
    for k in range(n_steps):
        x = plain_rk4(paper_rhs, k * H, H, x, DEFAULT_N, 0.0, 0.0)
        e_paper.append(plant.energy(x))
    d_phys, d_paper = _rel_drift(e_phys, e_scale), _rel_drift(e_paper, e_scale)
    print(f"\nenergy over 2 s, {case} (E_kin+spring = {e_scale:.4g} J), n_substeps={DEFAULT_N}: "
          f"relative drift physical C {d_phys:.2e}, paper's eq. (30) {d_paper:.2e}")
    assert d_phys < ENERGY_TOL[case]
    # measured ratio paper/physical: 2.5e9 (moving_arm), 9.4e3 (paper_initial_state)
    assert d_paper > 1e3 * d_phys
    assert d_paper > 1e-2


def test_energy_drift_is_integration_error():
    """The physical drift is RK4 truncation: it shrinks at >= 4th order with n_substeps."""
    p = ENERGY_PARAMS
    x0 = _energy_cases()["moving_arm"]
    drifts = []
    for n in (1, 2, 4):
        plant = CablePlantModel(dataclasses.replace(p, n_substeps=n))
        plant.state = list(x0)
        e0 = plant.energy()
        for k in range(500):
            plant.step(k * H, H, 0.0, 0.0)
        drifts.append(abs(plant.energy() - e0))
    assert drifts[0] / drifts[1] > 12 and drifts[1] / drifts[2] > 12, drifts


# ------------------------------------------------------------------ equilibrium
def test_static_equilibrium_against_gravity_without_coulomb():
    # theta* = q* + k_p^-1 G(q*), tau = G(q*), dq = dtheta = 0, tau_d = 0, no Coulomb
    # friction: the round-off residual of k_p (theta* - q*) - G (~1e-12 N.m) has
    # nothing to hold it, so this checks the smooth model's rest state.
    p = PlantParams(tau_d_amplitude=0.0, F_c=(0.0, 0.0))
    x0, g = equilibrium(p)
    X = run_plant(p, x0, [g] * 1000)
    dev = np.abs(X - np.array(x0)).max()
    print(f"\nstatic equilibrium (F_c = 0) over 1 s: max state deviation {dev:.1e}")
    assert dev < 1e-12
    # with the disturbance on (and no Coulomb friction to hold it) the arm moves
    p_d = dataclasses.replace(p, tau_d_amplitude=1.0)
    X_d = run_plant(p_d, x0, [g] * 1000)
    assert np.abs(X_d[-1, :2] - np.array(x0[:2])).max() > 1e-2


@pytest.mark.parametrize("amp", [0.0, 1.0, 4.9])
def test_static_equilibrium_with_default_friction_holds(amp):
    """At rest with |net torque| <= F_c both links stay stuck: dq exactly 0, q exactly constant.

    Default friction (F_c = 5 N.m); the disturbance (default 1 N.m, and 4.9 N.m) acts on
    both joints and stays below F_c, so the stick-slip reference keeps both links
    stuck. Plain RK4 with sign(0) = 0 settles on a spurious fixed point instead
    (round-off flips the friction sign: dq ~ (5.9e-4, -1.6e-3) rad/s, and a creep of
    1.5e-3 rad/s under the 1 N.m disturbance).
    """
    p = PlantParams(tau_d_amplitude=amp)
    x0, g = equilibrium(p)
    taus = [g] * 1000
    X_ref, modes = StickSlipReference(p).run(x0, taus)
    assert np.all(modes == 0)
    assert np.all(X_ref[:, :4] == np.array(x0[:4]))
    for n in (1, DEFAULT_N, 16):
        X, M, plant = run_plant_modes(p, x0, taus, n)
        assert np.all(M == 0)
        assert np.all(X[:, :4] == np.array(x0[:4]))  # exact: no velocity, no creep
        assert np.abs(X[:, 4:] - np.array(x0[4:])).max() < 1e-12  # the motors see only round-off
        out = plant.outputs(len(taus) * H)
        assert out[4] == 0.0 and out[5] == 0.0  # ddq of a stuck link
        st = plant.friction_stats
        assert st["stops"] == st["releases"] == st["fallbacks"] == 0
    print(f"\nat rest, F_c = 5 N.m, tau_d amplitude {amp} N.m: both links stuck, dq = 0 and q constant exactly")


def _preloaded(p: PlantParams, r=(0.0, 0.0), q=(0.3, -0.4)):
    """At rest at q with the springs preloaded to hold G(q) + r: net non-friction torque r."""
    g = gravity(p, *q)
    return [q[0], q[1], 0.0, 0.0, q[0] + (g[0] + r[0]) / p.k_p[0], q[1] + (g[1] + r[1]) / p.k_p[1], 0.0, 0.0], g


def test_release_when_torque_exceeds_static_limit_and_coupled_release():
    """Link 2 is released when its net torque passes F_c; its acceleration then pulls link 1 loose.

    Both links at rest under gravity, no disturbance; link 1 holds a net torque of
    -4.5 N.m (within F_c = 5), the motor torque of joint 2 ramps at 10 N.m/s. The
    reference releases link 2 at t = 0.5005 s (in the direction of its net torque),
    and link 1 at 0.534 s: while link 2 accelerates, the friction that holds link 1
    is r1 - M12 ddq2 (coupling through M), and it reaches -F_c. With the ramp capped
    at 4.8 N.m nothing moves (the cable's overshoot at the cap stays below F_c).
    """
    p = PlantParams(tau_d_amplitude=0.0)
    x0, g = _preloaded(p, (-4.5, 0.0))
    for cap, expected in ((4.8, []), (100.0, [(1, (0, 1)), (0, (-1, 1))])):
        taus = [(g[0] - 4.5, g[1] + min(10.0 * k * H, cap)) for k in range(1000)]
        ref = StickSlipReference(p)
        X_ref, modes = ref.run(x0, taus)
        assert [(e[1], e[3]) for e in ref.events if e[2] == "release"] == expected
        for n in (1, DEFAULT_N, 16):
            X, M, plant = run_plant_modes(p, x0, taus, n)
            assert np.array_equal(M, modes)
            err = np.abs(X[:, :2] - X_ref[:, :2]).max()
            st = plant.friction_stats
            assert st["releases"] == len(expected) and st["stops"] == 0 and st["fallbacks"] == 0
            for i in range(2):  # while stuck: exactly at rest
                assert np.all(X[M[:, i] == 0, 2 + i] == 0.0)
                assert np.all(X[M[:, i] == 0, i] == x0[i])
            if expected:
                print(f"\nramped release, n_substeps={n:2d}: releases at the reference's steps "
                      f"({[round(float(e[0]), 4) for e in ref.events]} s), max |q err| = {err:.1e} rad")
                # measured 5.8e-10 (n = 1), 1.5e-12 (4), 1.5e-14 (16)
                assert err < (1e-9 if n == 1 else 1e-11)
            else:
                assert err == 0.0


def test_both_links_at_zero_velocity_one_above_its_static_limit():
    """dq = 0 is not 'stuck' by itself: the first step decides, consistently for both links.

    Link 2's spring holds 10 N.m more than gravity needs (above F_c = 5): it must slip
    forward. If link 1 stayed stuck its holding friction would be -M12 ddq2 = -10.8 N.m,
    beyond F_c, so it slips backward: the consistent pair of modes is (-1, +1) (the
    reference's too). Later link 1 stops and sticks.
    """
    p = PlantParams(tau_d_amplitude=0.0)
    x0, g = _preloaded(p, (0.0, 10.0))
    taus = [(g[0], g[1] + 10.0)] * 300
    ref = StickSlipReference(p)
    assert ref.initial_modes(0.0, x0) == [-1, 1]
    plant = CablePlantModel(p)
    plant.state = list(x0)
    assert plant.friction_modes(0.0) == (-1, 1)
    X_ref, modes = ref.run(x0, taus)
    X, M, plant = run_plant_modes(p, x0, taus)
    assert np.array_equal(M, modes)
    assert X[1, 2] < 0.0 < X[1, 3]
    assert (M[:, 0] == 0).sum() > 100  # link 1 sticks at 0.161 s
    err = np.abs(X[:, :2] - X_ref[:, :2]).max()
    print(f"\nboth links at rest, one above its limit: modes (-1, +1) then link 1 sticks; max |q err| = {err:.1e} rad")
    assert err < 1e-10  # measured 2.9e-11


def test_friction_free_joint_never_sticks():
    """F_c = 0 on a joint: no stick, no events; at dq = 0 it simply follows the smooth model."""
    p = PlantParams(F_c=(0.0, 5.0), tau_d_amplitude=3.0, tau_d_frequency=20.0)
    x0, g = _preloaded(p)
    taus = [g] * 300
    X, M, plant = run_plant_modes(p, x0, taus)
    assert np.all(M[1:, 0] != 0) and np.abs(X[:, 2]).max() > 0.0
    assert np.all(X[:, 3] == 0.0)  # link 2 held by its 5 N.m (the disturbance peaks at 3 N.m)
    assert plant.friction_stats["fallbacks"] == 0


# --------------------------------------------------------------- parameters
@pytest.mark.parametrize(
    "kwargs, name, shown",
    [
        (dict(m2=-1.0), "m2", "-1.0"),
        (dict(m1=0.0), "m1", "0.0"),
        (dict(l2=float("nan")), "l2", "nan"),
        (dict(g=-9.8), "g", "-9.8"),
        (dict(F_c=(5.0, -1.0)), "F_c[2]", "-1.0"),
        (dict(k_p=(0.0, 1e4)), "k_p[1]", "0.0"),
        (dict(J=(0.5, float("inf"))), "J[2]", "inf"),
        (dict(F_v=(5.0, 5.0, 5.0)), "F_v", "(5.0, 5.0, 5.0)"),
        (dict(n_substeps=0), "n_substeps", "0"),
        (dict(n_substeps=-3), "n_substeps", "-3"),
        (dict(n_substeps=2.5), "n_substeps", "2.5"),
        (dict(n_substeps=True), "n_substeps", "True"),
        (dict(n_substeps=10001), "n_substeps", "10001"),
        (dict(l2=1e-300), "l2", "1e-300"),  # the model's arithmetic would fail (division by zero)
        (dict(m2=1e-300), "m2", "1e-300"),
        (dict(dq_0=(1e300, 0.0)), "dq_0[1]", "1e+300"),
    ],
)
def test_invalid_parameters_are_rejected_by_name(kwargs, name, shown):
    with pytest.raises(ParameterError) as info:
        PlantParams(**kwargs)
    msg = str(info.value)
    assert name in msg and shown in msg, msg


@pytest.mark.parametrize("kwargs", [dict(m1=1e-6, m2=1e-6, l1=1e-6, l2=1e-6, J=(1e-6, 1e-6)),
                                    dict(m1=1e6, m2=1e-6, l1=1e6, l2=1e-6), dict(dq_0=(1e6, -1e6)),
                                    dict(k_p=(1e-6, 1e-6), k_d=(0.0, 0.0), F_v=(0.0, 0.0), F_c=(0.0, 0.0))])
def test_parameters_at_their_bounds_give_finite_steps_or_report_divergence(kwargs):
    """At the edges of the allowed ranges a step is finite, or it raises PlantDiverged naming the step."""
    model = CablePlantModel(PlantParams(**kwargs))
    for k in range(5):
        try:
            model.step(k * H, H, 1.0, -1.0)
        except ArithmeticError as exc:
            assert "the plant diverged in the step from t = " in str(exc), exc
            return
        assert all(math.isfinite(v) for v in model.outputs((k + 1) * H))


def test_flat_names_and_replace_flat():
    p = PlantParams()
    names = [f.name for f in flatten(p)]
    assert len(names) == len(set(names))
    assert {"m2", "F_c[1]", "F_c[2]", "k_p[2]", "n_substeps", "tau_d_amplitude", "q_0[1]"} <= set(names)
    flat = {f.name: f for f in flatten(p)}
    assert flat["n_substeps"].is_integer and flat["n_substeps"].value == 4
    assert flat["k_p[2]"].value == 1.0e4 and flat["k_p[2]"].unit == "N.m/rad"
    q = replace_flat(p, {"F_c[2]": 3.0, "n_substeps": 8, "m2": 2}, "plant")
    assert q.F_c == (5.0, 3.0) and q.n_substeps == 8 and q.m2 == 2.0 and p.F_c == (5.0, 5.0)
    with pytest.raises(ParameterError) as info:
        replace_flat(p, {"m3": 1.0}, "plant")
    msg = str(info.value)
    assert "m3" in msg and all(n in msg for n in ("m2", "F_c[1]", "k_p[2]", "n_substeps"))
    with pytest.raises(ParameterError, match=r"k_p\[2\] = -1"):
        replace_flat(p, {"k_p[2]": -1}, "plant")
    with pytest.raises(ParameterError, match="n_substeps"):
        replace_flat(p, {"n_substeps": 0}, "plant")


@pytest.mark.parametrize("kwargs", [dict(F_c=5.0), dict(m2=(1.0, 2.0)), dict(m2="2.0")])
def test_wrong_shape_or_type_is_rejected(kwargs):
    with pytest.raises(ParameterError):
        PlantParams(**kwargs)


# ---------------------------------------------------------- M(q) and C(q, dq)
def test_mass_matrix_symmetric_positive_definite():
    for p in (PlantParams(), PlantParams(m1=0.1, m2=5.0, l1=0.3, l2=2.0)):
        plant = CablePlantModel(p)
        for q2 in np.linspace(-2 * math.pi, 2 * math.pi, 721):
            m = mass_matrix_np(plant, q2)
            assert np.array_equal(m, m.T)
            assert np.all(np.linalg.eigvalsh(m) > 0.0)
            # closed form: det M = l1^2 l2^2 m2 (m1 + m2 sin^2 q2) > 0
            det = p.l1 ** 2 * p.l2 ** 2 * p.m2 * (p.m1 + p.m2 * math.sin(q2) ** 2)
            assert math.isclose(np.linalg.det(m), det, rel_tol=1e-9)


def _coriolis_vector_of_plant(q, dq):
    """C(q, dq) dq as the plant computes it: -M ddq with g = 0, no friction, tau_j = 0."""
    p = PlantParams(g=0.0, F_v=(0.0, 0.0), F_c=(0.0, 0.0), tau_d_amplitude=0.0)
    plant = CablePlantModel(p)
    x = [q[0], q[1], dq[0], dq[1], q[0], q[1], dq[0], dq[1]]
    d = plant.derivatives(0.0, x, 0.0, 0.0)
    return -mass_matrix_np(plant, q[1]) @ np.array(d[2:4])


def test_mdot_minus_2c_is_skew_symmetric():
    plant = CablePlantModel()
    eps = 1e-6

    def dM_dq2(q2):
        return (mass_matrix_np(plant, q2 + eps) - mass_matrix_np(plant, q2 - eps)) / (2 * eps)

    rng = np.random.default_rng(7)
    for q2 in np.linspace(-math.pi, math.pi, 73):
        for _ in range(4):
            q = np.array([rng.uniform(-3, 3), q2])
            dq = rng.normal(0, 2, 2)
            # Christoffel symbols of the first kind from numerical derivatives of M
            # (M depends on q2 only): C_ij = sum_k 1/2 (dM_ij/dq_k + dM_ik/dq_j - dM_jk/dq_i) dq_k
            dM = [np.zeros((2, 2)), dM_dq2(q2)]
            C = np.zeros((2, 2))
            for i in range(2):
                for j in range(2):
                    C[i, j] = sum(0.5 * (dM[k][i, j] + dM[j][i, k] - dM[i][j, k]) * dq[k] for k in range(2))
            # the plant's C dq is this one
            assert np.allclose(C @ dq, _coriolis_vector_of_plant(q, dq), rtol=1e-7, atol=1e-8)
            Mdot = dM[1] * dq[1]
            N = Mdot - 2.0 * C
            assert np.allclose(N, -N.T, atol=1e-8)
            # hence dq' (Mdot - 2C) dq = 0 for the plant's Coriolis vector ...
            cdq = _coriolis_vector_of_plant(q, dq)
            assert abs(dq @ Mdot @ dq - 2.0 * dq @ cdq) < 1e-7 * (1 + dq @ dq) ** 1.5
            # ... and not for the paper's printed eq. (30) (its power is B s2 dq2 (dq1^2 - dq2^2))
            b = plant.params.l1 * plant.params.l2 * plant.params.m2
            cdq_paper = cdq + np.array([0.0, b * math.sin(q2) * (dq[1] ** 2 - dq[0] ** 2)])
            expected = -2.0 * dq[1] * b * math.sin(q2) * (dq[1] ** 2 - dq[0] ** 2)
            assert math.isclose(dq @ Mdot @ dq - 2.0 * dq @ cdq_paper, expected, rel_tol=1e-6, abs_tol=1e-7)
