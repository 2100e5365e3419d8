"""Comparison metrics of section 4, computed from a run's recorded table (CSV).

All metrics are per joint i and take the recorded rows at t_k = k h:

- ``rms_e`` / ``rms_e_steady``: RMS of e = qd - q over the whole run / over t > 2 s;
- ``max_abs_e_steady``: max |e| for t > 2 s;
- ``t_reach``: the first t_k with |e_k| < 0.01 rad (None if never);
- ``rms_tau``, ``max_abs_tau``: RMS and max of |tau| over the run;
- ``chattering``: RMS of the per-step change tau_k - tau_{k-1} [N.m];
- ``k_hat_final``, ``k_hat_max``: the adaptive gain (adaptive laws only);
- ``tde_err_max``, ``tde_err_rms_steady``: the TDE error H - H_hat, with the
  true H_k = tau_k - M_bar ddq_k from eq. (4) (ddq_k the plant's exact
  acceleration at t_k, tau_k the torque applied over [t_k, t_k + h]) and
  H_hat the controller's own estimate (TDE laws only);
- Van's law: ``singular_max`` (max of |de|^(1 - c_bar_2)) and the number of
  steps where it exceeds 10 and 100 (``singular_gt_10``, ``singular_gt_100``).
"""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

STEADY_FROM = 2.0
REACH_TOL = 0.01

METRIC_COLUMNS = ("rms_e", "rms_e_steady", "max_abs_e_steady", "t_reach", "rms_tau", "max_abs_tau", "chattering",
                  "k_hat_final", "k_hat_max", "tde_err_max", "tde_err_rms_steady", "singular_max",
                  "singular_gt_10", "singular_gt_100")


def _rms(x: np.ndarray) -> float | None:
    return float(np.sqrt(np.mean(x * x))) if x.size else None


def joint_metrics(table: Mapping[str, np.ndarray], joint: int, m_bar: float | None) -> dict[str, Any]:
    """Metrics of one joint from a mapping column name -> array (a DataFrame works)."""
    i = joint
    t = np.asarray(table["time"], dtype=float)
    steady = t > STEADY_FROM
    e = np.asarray(table[f"reference.qd[{i}]"]) - np.asarray(table[f"plant.q[{i}]"])
    tau = np.asarray(table[f"controller.tau[{i}]"])
    reached = np.flatnonzero(np.abs(e) < REACH_TOL)
    out: dict[str, Any] = {
        "rms_e": _rms(e),
        "rms_e_steady": _rms(e[steady]),
        "max_abs_e_steady": float(np.max(np.abs(e[steady]))) if steady.any() else None,
        "t_reach": float(t[reached[0]]) if reached.size else None,
        "rms_tau": _rms(tau),
        "max_abs_tau": float(np.max(np.abs(tau))),
        "chattering": _rms(np.diff(tau)),
    }
    names = set(table.keys())
    if f"controller.k_hat[{i}]" in names:
        k_hat = np.asarray(table[f"controller.k_hat[{i}]"])
        out["k_hat_final"] = float(k_hat[-1])
        out["k_hat_max"] = float(np.max(k_hat))
    if f"controller.H_hat[{i}]" in names and m_bar is not None:
        h_true = tau - m_bar * np.asarray(table[f"plant.ddq[{i}]"])
        err = h_true - np.asarray(table[f"controller.H_hat[{i}]"])
        out["tde_err_max"] = float(np.max(np.abs(err)))
        out["tde_err_rms_steady"] = _rms(err[steady])
    if f"controller.singular_term[{i}]" in names:
        s = np.asarray(table[f"controller.singular_term[{i}]"])
        out["singular_max"] = float(np.max(s))
        out["singular_gt_10"] = int(np.count_nonzero(s > 10.0))
        out["singular_gt_100"] = int(np.count_nonzero(s > 100.0))
    return out


def run_metrics(table, controller_params: Mapping[str, float]) -> dict[int, dict[str, Any]]:
    """{joint: metrics} for a run, given the controller's flat parameters (for M_bar)."""
    return {i: joint_metrics(table, i, controller_params.get(f"M_bar[{i}]")) for i in (1, 2)}
