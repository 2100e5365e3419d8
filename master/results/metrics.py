"""The metrics of a run (section 4's comparison), computed from its full-rate table, one chunk of rows at a time.

Every metric is per joint i, over the recorded rows t_k = k h, and named ``metric[i]``
everywhere (sidecar, runs.csv, trials.csv, reports):

- ``rms_e`` / ``rms_e_steady``: RMS of e = qd - q over the whole run / over t > 2 s;
- ``max_abs_e_steady``: max |e| for t > 2 s;
- ``t_reach``: the first t_k with |e_k| < 0.01 rad (None if never);
- ``rms_tau``, ``max_abs_tau``: RMS and max of |tau| over the run;
- ``rms_tau_steady``, ``max_abs_tau_steady``: the same over t > 2 s, the effort while tracking
  without the start-up peak that the initial error sets;
- ``chattering``: RMS of the per-step change tau_k - tau_{k-1} [N.m];
- ``k_hat_final``, ``k_hat_max``: the adaptive gain (adaptive laws only);
- ``tde_err_max``, ``tde_err_rms_steady``: the TDE error H - H_hat, with the
  true H_k = tau_k - M_bar ddq_k from eq. (4) (ddq_k the plant's exact
  acceleration at t_k, tau_k the torque applied over [t_k, t_k + h]) and
  H_hat the controller's own estimate (TDE laws only);
- Van's law: ``singular_max`` (max of |de|^(1 - c_bar_2)) and the number of
  steps where it exceeds 10 and 100 (``singular_gt_10``, ``singular_gt_100``).

A metric over an empty stretch (the steady phase of a run shorter than 2 s) is None.
:class:`RunningMetrics` accumulates them chunk by chunk, so that a streamed run needs no
table in memory; over one chunk its values are those of the whole table's numpy reductions.
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

STEADY_FROM = 2.0  # s: the steady phase is t > STEADY_FROM
REACH_TOL = 0.01  # rad
JOINTS = (1, 2)
K_HAT_UNIT = "rad/s² (proposed), rad/s (Van)"  # k_hat_1 of eq. (12), k_hat_2 of eq. (21)

#: metric -> (unit, definition)
METRICS: dict[str, tuple[str, str]] = {
    "rms_e": ("rad", "RMS of the tracking error e = qd - q over the whole run"),
    "rms_e_steady": ("rad", f"RMS of e over the steady phase t_k > {STEADY_FROM:g} s"),
    "max_abs_e_steady": ("rad", f"max |e| over the steady phase t_k > {STEADY_FROM:g} s"),
    "t_reach": ("s", f"the first t_k with |e_k| < {REACH_TOL:g} rad (empty: never)"),
    "rms_tau": ("N·m", "RMS of the motor torque tau over the whole run"),
    "max_abs_tau": ("N·m", "max |tau| over the whole run, initial transient included"),
    "rms_tau_steady": ("N·m", f"RMS of tau over the steady phase t_k > {STEADY_FROM:g} s"),
    "max_abs_tau_steady": ("N·m", f"max |tau| over the steady phase t_k > {STEADY_FROM:g} s: the effort while "
                                  "tracking, without the start-up peak"),
    "chattering": ("N·m", "RMS of the change of torque per step, tau_k - tau_(k-1): how much tau chatters"),
    "k_hat_final": (K_HAT_UNIT, "the adaptive gain at the last row: k_hat_1 of eq. (12) for the proposed law, "
                                "k_hat_2 of eq. (21) for Van's (adaptive laws only)"),
    "k_hat_max": (K_HAT_UNIT, "the largest value of the adaptive gain over the run (adaptive laws only)"),
    "tde_err_max": ("N·m", "max |H - H_hat| over the whole run: the TDE error, with the true H_k = tau_k - M_bar "
                           "ddq_k of eq. (4) (ddq_k the plant's exact acceleration) and H_hat the controller's "
                           "estimate of eq. (15) (TDE laws only)"),
    "tde_err_rms_steady": ("N·m", f"RMS of H - H_hat over the steady phase t_k > {STEADY_FROM:g} s "
                                  "(TDE laws only)"),
    "singular_max": ("(rad/s)^(1-c̄₂)", "max of Van's singular element |de|^(1 - c_bar_2), de = dqd - dq "
                                        "(Van's law only)"),
    "singular_gt_10": ("steps", "number of rows where |de|^(1 - c_bar_2) > 10 (Van's law only)"),
    "singular_gt_100": ("steps", "number of rows where |de|^(1 - c_bar_2) > 100 (Van's law only)"),
}
METRIC_COLUMNS = tuple(METRICS)
#: every metric of a run as ``metric[joint]``, metric by metric
METRIC_NAMES = tuple(f"{m}[{i}]" for m in METRIC_COLUMNS for i in JOINTS)


def metric_unit(name: str) -> str:
    """The unit of a metric, with or without its joint index (``rms_e_steady[1]`` -> ``rad``)."""
    return METRICS[name.partition("[")[0]][0]


class _Joint:
    """The running sums and extremes of one joint's metrics."""

    def __init__(self, col: Mapping[str, int], i: int, m_bar: float | None) -> None:
        self.qd, self.q, self.tau = col[f"reference.qd[{i}]"], col[f"plant.q[{i}]"], col[f"controller.tau[{i}]"]
        self.k_hat = col.get(f"controller.k_hat[{i}]")
        self.tde = (col[f"controller.H_hat[{i}]"], col[f"plant.ddq[{i}]"], m_bar) \
            if f"controller.H_hat[{i}]" in col and m_bar is not None else None
        self.singular = col.get(f"controller.singular_term[{i}]")
        self.e2 = self.e2_steady = self.tau2 = self.tau2_steady = self.dtau2 = self.tde2_steady = 0.0
        self.e_steady_max = self.tau_max = self.tau_steady_max = self.tde_max = self.k_hat_max = -math.inf
        self.singular_max = -math.inf
        self.t_reach: float | None = None
        self.last_tau: float | None = None
        self.k_hat_final = math.nan
        self.gt_10 = self.gt_100 = 0

    def add(self, chunk: np.ndarray, t: np.ndarray, steady: np.ndarray) -> None:
        e = chunk[:, self.qd] - chunk[:, self.q]
        tau = chunk[:, self.tau]
        es = e[steady]
        self.e2 += float(np.sum(e * e))
        self.e2_steady += float(np.sum(es * es))
        if es.size:
            self.e_steady_max = max(self.e_steady_max, float(np.max(np.abs(es))))
        if self.t_reach is None:
            reached = np.flatnonzero(np.abs(e) < REACH_TOL)
            if reached.size:
                self.t_reach = float(t[reached[0]])
        self.tau2 += float(np.sum(tau * tau))
        self.tau_max = max(self.tau_max, float(np.max(np.abs(tau))))
        ts = tau[steady]
        self.tau2_steady += float(np.sum(ts * ts))
        if ts.size:
            self.tau_steady_max = max(self.tau_steady_max, float(np.max(np.abs(ts))))
        dtau = np.diff(tau) if self.last_tau is None else np.diff(tau, prepend=self.last_tau)
        self.dtau2 += float(np.sum(dtau * dtau))
        self.last_tau = float(tau[-1])
        if self.k_hat is not None:
            k_hat = chunk[:, self.k_hat]
            self.k_hat_final = float(k_hat[-1])
            self.k_hat_max = max(self.k_hat_max, float(np.max(k_hat)))
        if self.tde is not None:
            h_hat, ddq, m_bar = self.tde
            err = tau - m_bar * chunk[:, ddq] - chunk[:, h_hat]
            err_s = err[steady]
            self.tde_max = max(self.tde_max, float(np.max(np.abs(err))))
            self.tde2_steady += float(np.sum(err_s * err_s))
        if self.singular is not None:
            s = chunk[:, self.singular]
            self.singular_max = max(self.singular_max, float(np.max(s)))
            self.gt_10 += int(np.count_nonzero(s > 10.0))
            self.gt_100 += int(np.count_nonzero(s > 100.0))

    def values(self, rows: int, steady_rows: int) -> dict[str, Any]:
        def rms(total: float, n: int) -> float | None:
            return math.sqrt(total / n) if n else None

        out: dict[str, Any] = {
            "rms_e": rms(self.e2, rows), "rms_e_steady": rms(self.e2_steady, steady_rows),
            "max_abs_e_steady": self.e_steady_max if steady_rows else None, "t_reach": self.t_reach,
            "rms_tau": rms(self.tau2, rows), "max_abs_tau": self.tau_max,
            "rms_tau_steady": rms(self.tau2_steady, steady_rows),
            "max_abs_tau_steady": self.tau_steady_max if steady_rows else None, "chattering": rms(self.dtau2, rows - 1),
        }
        if self.k_hat is not None:
            out.update(k_hat_final=self.k_hat_final, k_hat_max=self.k_hat_max)
        if self.tde is not None:
            out.update(tde_err_max=self.tde_max, tde_err_rms_steady=rms(self.tde2_steady, steady_rows))
        if self.singular is not None:
            out.update(singular_max=self.singular_max, singular_gt_10=self.gt_10, singular_gt_100=self.gt_100)
        return out


class RunningMetrics:
    """The metrics of a run, fed chunk by chunk (:meth:`add`) with the rows of its table.

    ``columns``: the table's column names; ``controller_params``: the controller's flat parameters
    (``M_bar[i]`` gives the TDE error; without it there is none).
    """

    def __init__(self, columns: Sequence[str], controller_params: Mapping[str, Any]) -> None:
        col = {name: j for j, name in enumerate(columns)}
        self._t = col["time"]
        self._joints = {i: _Joint(col, i, controller_params.get(f"M_bar[{i}]")) for i in JOINTS
                        if f"controller.tau[{i}]" in col}
        self.rows = self.steady_rows = 0

    def add(self, chunk: np.ndarray) -> None:
        """Add the next rows (float64, shape (m, len(columns)))."""
        if not len(chunk):
            return
        t = chunk[:, self._t]
        steady = t > STEADY_FROM
        self.rows += len(chunk)
        self.steady_rows += int(np.count_nonzero(steady))
        for joint in self._joints.values():
            joint.add(chunk, t, steady)

    def per_joint(self) -> dict[int, dict[str, Any]]:
        """{joint: {metric: value}} of the rows added (a metric a law does not have is absent)."""
        return {i: joint.values(self.rows, self.steady_rows) if self.rows else {} for i, joint in self._joints.items()}

    def values(self) -> dict[str, Any]:
        """Every metric as ``metric[joint]`` (:data:`METRIC_NAMES`), None where undefined."""
        per_joint = self.per_joint()
        return {f"{m}[{i}]": per_joint.get(i, {}).get(m) for m in METRIC_COLUMNS for i in JOINTS}


def metrics_of(result: Any) -> dict[str, Any]:
    """Every metric of a :class:`master.cosim.RunResult` held in memory, as ``metric[joint]``."""
    from fmu_support.paramspec import flat_dict

    running = RunningMetrics(result.columns, flat_dict(result.spec.controller_params))
    running.add(result.data)
    return running.values()


def run_metrics(table: Mapping[str, np.ndarray], controller_params: Mapping[str, Any]) -> dict[int, dict[str, Any]]:
    """{joint: metrics} of a whole table (column name -> values; a DataFrame works)."""
    names = list(table.keys())
    running = RunningMetrics(names, controller_params)
    running.add(np.column_stack([np.asarray(table[n], dtype=float) for n in names]))
    return running.per_joint()


def joint_metrics(table: Mapping[str, np.ndarray], joint: int, m_bar: float | None) -> dict[str, Any]:
    """The metrics of one joint of a whole table."""
    return run_metrics(table, {} if m_bar is None else {f"M_bar[{joint}]": m_bar})[joint]
