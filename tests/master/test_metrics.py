"""Comparison metrics on synthetic signals with closed-form values."""
import math

import numpy as np
import pytest

from master.results.metrics import joint_metrics


def table(n=4001, h=1e-3):
    t = np.arange(n) * h  # 0 .. 4 s
    e = np.where(t < 1.5, 0.05, 0.002 * np.sin(2 * math.pi * t))  # |e| < 0.01 from t = 1.5 s
    tau = 3.0 * np.cos(2 * math.pi * t)
    ddq = np.full(n, 2.0)
    return {
        "time": t,
        "reference.qd[1]": e + 1.0, "plant.q[1]": np.ones(n),
        "controller.tau[1]": tau,
        "plant.ddq[1]": ddq,
        "controller.H_hat[1]": tau - 0.5 * ddq + 0.1,  # H - H_hat = -0.1 exactly (M_bar = 0.5)
        "controller.k_hat[1]": np.minimum(1.0 + t, 3.0),
        "controller.singular_term[1]": np.where(np.arange(n) % 100 == 0, 150.0, 5.0),
    }


def test_closed_forms():
    m = joint_metrics(table(), 1, 0.5)
    # steady phase t > 2 s: e = 0.002 sin(2 pi t) over whole periods (2 .. 4 s, 2000 samples): RMS 0.002/sqrt(2)
    assert m["rms_e_steady"] == pytest.approx(0.002 / math.sqrt(2), rel=1e-3)
    assert m["max_abs_e_steady"] == pytest.approx(0.002, rel=1e-5)
    assert m["t_reach"] == pytest.approx(1.5, abs=1e-12)
    assert m["max_abs_tau"] == pytest.approx(3.0)
    assert m["rms_tau"] == pytest.approx(3.0 / math.sqrt(2), rel=1e-3)
    # steady phase t > 2 s: 3 cos(2 pi t) over 2 whole periods, its peaks at t = 3 and 4 s included
    assert m["max_abs_tau_steady"] == pytest.approx(3.0, rel=1e-12)
    assert m["rms_tau_steady"] == pytest.approx(3.0 / math.sqrt(2), rel=1e-3)
    # per-step change of 3 cos(2 pi t): RMS of the difference ~ 3 * 2 pi * h / sqrt(2)
    assert m["chattering"] == pytest.approx(3.0 * 2 * math.pi * 1e-3 / math.sqrt(2), rel=1e-3)
    assert m["tde_err_max"] == pytest.approx(0.1, rel=1e-12)
    assert m["tde_err_rms_steady"] == pytest.approx(0.1, rel=1e-12)
    assert m["k_hat_final"] == 3.0 and m["k_hat_max"] == 3.0
    assert m["singular_max"] == 150.0
    assert m["singular_gt_10"] == m["singular_gt_100"] == 41  # k = 0, 100, ..., 4000


def test_missing_signals_give_no_metric_and_short_runs_no_steady_phase():
    tab = {k: v[:1500] for k, v in table().items() if "k_hat" not in k and "singular" not in k}
    m = joint_metrics(tab, 1, None)
    assert m["rms_e_steady"] is None and m["max_abs_e_steady"] is None
    assert m["rms_tau_steady"] is None and m["max_abs_tau_steady"] is None
    assert m["t_reach"] is None  # |e| = 0.05 throughout the first 1.5 s
    assert "k_hat_final" not in m and "singular_max" not in m and "tde_err_max" not in m
