"""REPORT.md's claims on hand-made runs: a positive minimum error is no overshoot, a run that failed or diverged
is named and left out of the verdicts, a claim about a failed run is not judged."""
from __future__ import annotations

import numpy as np

from master.studies.compare_report import _claim_pids, _claim_steady, _Scenario

T = np.arange(0, 3.001, 0.001)


def _run(e: np.ndarray, status: str = "ok", message: str = "") -> tuple[dict, dict]:
    qd = np.sin(T)
    return {"time": T, "reference.qd[1]": qd, "plant.q[1]": qd - e}, {"status": status, "message": message}


def _rows(values: dict[str, tuple[float | None, float | None]]) -> list[dict]:
    """metrics rows: controller -> (rms_e_steady, t_reach), the same on both joints."""
    return [{"scenario": "sine", "controller": c, "joint": j, "rms_e_steady": steady, "t_reach": reach,
             "max_abs_tau": 100.0} for c, (steady, reach) in values.items() for j in (1, 2)]


def test_a_positive_minimum_error_is_no_overshoot_below_zero():
    tables = {("sine", "pid1"): _run(0.05 * np.exp(-T) + 1e-3), ("sine", "pid2"): _run(0.05 * np.cos(5 * T))}
    sc = _Scenario("sine", _rows({"pid1": (1e-3, 0.5), "pid2": (2e-3, 0.4)}), tables, {}, ["pid1", "pid2"])
    lines = "".join(_claim_pids(sc, 3.0))
    pid1 = next(line for line in lines.splitlines() if line.startswith("- PID 1, joint 1"))
    pid2 = next(line for line in lines.splitlines() if line.startswith("- PID 2, joint 1"))
    assert "e stays above zero (min e = 0.00777 rad): no overshoot below zero" in pid1, pid1
    assert "e changes sign 0 times" in pid1
    assert "overshoot below zero: min e = -0.05 rad" in pid2 and "e changes sign 3 times" in pid2, pid2
    assert "the worst-steady part is not judged: no other controller's run to compare with ended ok" in lines


def test_a_run_that_did_not_end_ok_is_named_and_left_out_of_the_verdict():
    tables = {("sine", c): _run(np.full_like(T, 1e-3)) for c in ("pid_fontsm", "pid1", "pid2")}
    tables[("sine", "pid_nftsm")] = _run(np.full_like(T, 1e-9), "diverged", "the plant diverged at t = 2.5 s")
    rows = _rows({"pid_fontsm": (1e-3, 0.5), "pid1": (2e-3, 0.1), "pid2": (3e-3, 0.2), "pid_nftsm": (1e-9, 0.01)})
    sc = _Scenario("sine", rows, tables, {}, ["pid_fontsm", "pid_nftsm", "pid1", "pid2", "tde_smc"])
    steady = "".join(_claim_steady(sc, 3.0))
    assert steady.count("The claim holds.") == 2  # the diverged run's tiny error does not count
    assert "Not in the verdict: Van's TDE adaptive PID-NFTSM (diverged: the plant diverged at t = 2.5 s); " \
           "TDE-based SMC (no result)." in steady
    pids = "".join(_claim_pids(sc, 3.0))
    assert "fastest: PID 1 -> the fastest-start part holds" in pids
    assert "the two worst steady RMS: PID 1, PID 2 -> the worst-steady part holds" in pids


def test_a_claim_about_a_failed_run_is_not_judged():
    tables = {("sine", "pid_fontsm"): _run(np.zeros_like(T), "failed", "controller: doStep returned Error"),
              ("sine", "pid1"): _run(np.full_like(T, 1e-3))}
    sc = _Scenario("sine", _rows({"pid_fontsm": (None, None), "pid1": (2e-3, 0.1)}), tables, {},
                   ["pid_fontsm", "pid1"])
    assert "".join(_claim_steady(sc, 3.0)).endswith(
        "- Not judged: the proposed control's run gave no steady phase (failed: controller: doStep returned Error).\n")
