"""The real FMUs (built with PythonFMU) run through the fmpy master."""
from __future__ import annotations

import dataclasses
import json
import math
import zipfile
from pathlib import Path

import numpy as np
import pytest

from controller_fmu import kernels
from controller_fmu.base import INPUT_NAMES
from controller_fmu.pid_fontsm import PidFontsmLaw
from master.config import RunSpec
from master.cosim import run
from master.results.csv_file import read_csv
from master.results.files import write_run
from master.results.metrics import metrics_of
from plant_fmu.dynamics import CablePlantModel
from plant_fmu.params import PlantParams
from tests.kernels import compiled_kernels

pytestmark = pytest.mark.fmu
H = 1e-3


@pytest.fixture(scope="module")
def gs_run(fmu_dir):
    return run(RunSpec(stop_time=2.0), str(fmu_dir), progress=False)


@pytest.fixture(scope="module")
def jacobi_run(fmu_dir):
    return run(RunSpec(stop_time=0.5, coupling="jacobi"), str(fmu_dir), progress=False)


@pytest.fixture(scope="module")
def fmu_kernels(fmu_dir, tmp_path_factory):
    """The fast form the PidFontsm FMU runs: compiled if it carries the extension, else the Python form."""
    with zipfile.ZipFile(fmu_dir / "PidFontsm.fmu") as z:
        if not any(n.rpartition("/")[2].startswith("_compiled.") for n in z.namelist()):
            return kernels
    return compiled_kernels(Path(kernels.__file__), tmp_path_factory.mktemp("controller_kernels"))


def state_rows(res):
    cols = [f"plant.{b}[{i}]" for b in ("q", "dq", "theta", "dtheta") for i in (1, 2)]
    # CablePlantModel.state order: q1 q2 dq1 dq2 th1 th2 dth1 dth2
    return np.column_stack([res.column(c) for c in cols])


def inputs_rows(res):
    names = []
    for n in INPUT_NAMES:
        comp = "reference" if n.startswith(("qd", "dqd", "ddqd")) else ("tde" if "delayed" in n else "plant")
        names.append(f"{comp}.{n}")
    return np.column_stack([res.column(c) for c in names])


def test_a_run_spec_is_validated_once_when_made(fmu_dir, monkeypatch):
    spec = RunSpec(stop_time=0.01)
    monkeypatch.setattr(RunSpec, "__post_init__", lambda self: pytest.fail("validated again"))
    res = run(spec, fmu_dir, progress=False)
    assert res.ok, res.message
    assert res.spec is spec and len(res.data) == 11


def test_full_closed_loop_runs_and_tracks(gs_run):
    res = gs_run
    assert res.ok, res.message
    assert res.data.shape[0] == 2001  # t = 0 .. 2 s, one row per 1 ms step, t = 0 included
    assert np.array_equal(res.column("time"), np.arange(2001) * H)  # integer step counter
    assert np.isfinite(res.data).all()
    # the paper's initial state: q(0) = -5 deg, dq(0) = 60 deg/s
    assert res.column("plant.q[1]")[0] == pytest.approx(-5 * math.pi / 180, abs=1e-15)
    assert res.column("plant.dq[2]")[0] == pytest.approx(60 * math.pi / 180, abs=1e-15)
    e = res.column("reference.qd[1]") - res.column("plant.q[1]")
    assert abs(e[0]) > 0.08  # starts 5 deg off
    assert np.max(np.abs(e[res.column("time") > 1.5])) < 5e-3  # and converges
    k_hat = res.column("controller.k_hat[1]")
    assert k_hat.min() >= 1.0 and k_hat.max() <= 10.0


def test_plant_fmu_steps_the_recorded_torque_over_the_same_step(gs_run):
    """Gauss-Seidel: row k+1's plant state is row k's state stepped with row k's tau (zero-order hold)."""
    res = gs_run
    x = state_rows(res)
    tau = np.column_stack([res.column("controller.tau[1]"), res.column("controller.tau[2]")])
    plant = CablePlantModel(PlantParams())
    for k in (0, 1, 7, 500, 1999):
        plant.state = list(x[k])
        plant.step(k * H, H, tau[k, 0], tau[k, 1])
        np.testing.assert_allclose(plant.state, x[k + 1], rtol=0, atol=1e-12)


def test_gauss_seidel_controller_uses_the_sample_of_the_same_instant(gs_run, fmu_kernels):
    """Replaying the FMI-free law on the recorded inputs reproduces the FMU's outputs at the same k."""
    res = gs_run
    u = inputs_rows(res)
    law = PidFontsmLaw(sample_period=H, fast=fmu_kernels)
    names = [f"controller.{n}" for n in PidFontsmLaw.output_names()]
    out = np.column_stack([res.column(c) for c in names])
    for k in range(len(u)):
        y = law.evaluate(list(u[k]))
        law.commit()
        if k in (0, 1, 2, 100, 2000):
            np.testing.assert_array_equal(y, out[k])


def test_jacobi_controller_output_is_one_step_late(jacobi_run, fmu_kernels):
    """Jacobi as an FMI engine runs the FMU graph: initial exchange, then everything one exchange late."""
    res = jacobi_run
    assert res.ok, res.message
    u = inputs_rows(res)
    names = [f"controller.{n}" for n in PidFontsmLaw.output_names()]
    out = np.column_stack([res.column(c) for c in names])
    law = PidFontsmLaw(sample_period=H, fast=fmu_kernels)
    # the initial exchange gives the controller its inputs at t_0 (TDE signals 0): row 0 is its sample 0
    assert not u[0, 10:].any()
    np.testing.assert_array_equal(law.evaluate(list(u[0])), out[0])
    # replaying the FMI-free law on the recorded inputs: the output read at t_{k+1} is the one of sample k
    for k in range(len(u) - 1):
        y = law.evaluate(list(u[k]))
        law.commit()
        np.testing.assert_array_equal(y, out[k + 1])
    # the plant received what was read at the same exchange (tau_0 over the first two steps)
    x = state_rows(res)
    plant = CablePlantModel(PlantParams())
    for k in (0, 1, 250):
        plant.state = list(x[k])
        plant.step(k * H, H, out[k, 0], out[k, 1])
        np.testing.assert_allclose(plant.state, x[k + 1], rtol=0, atol=1e-12)
    # the TDE signals of the applied torque arrive one exchange late: delayed(k - 1) at t_k
    tau, dq = out[:, 0], res.column("plant.dq[1]")
    td, ad = res.column("tde.tau_delayed[1]"), res.column("tde.ddq_delayed[1]")
    for k in range(len(u)):
        j = k - 2  # n_L = 1, one more step for the exchange
        if j < 0:
            assert td[k] == 0.0 and ad[k] == 0.0
        else:
            assert td[k] == tau[j]
            assert ad[k] == (dq[j + 1] - dq[j]) / H


@pytest.mark.parametrize("n", [1, 3])
def test_tde_signals_delivered_to_the_controller(fmu_dir, n):
    res = run(RunSpec(stop_time=0.05, tde_delay_steps=n), str(fmu_dir), progress=False)
    assert res.ok, res.message
    tau = res.column("controller.tau[2]")
    dq = res.column("plant.dq[2]")
    td = res.column("tde.tau_delayed[2]")
    ad = res.column("tde.ddq_delayed[2]")
    for k in range(len(tau)):
        j = k - n
        if j < 0:
            assert td[k] == 0.0 and ad[k] == 0.0
        else:
            assert td[k] == tau[j]
            assert ad[k] == (dq[j + 1] - dq[j]) / H


def test_csv_round_trip_and_sidecar(gs_run, tmp_path):
    paths = write_run(gs_run, tmp_path)
    df = read_csv(paths["csv"])
    assert list(df.columns) == gs_run.columns
    assert df.columns[0] == "time" and "plant.q[1]" in df.columns and "controller.tau[2]" in df.columns
    assert "reference.qd[1]" in df.columns
    np.testing.assert_array_equal(df.to_numpy(), gs_run.data)  # bit for bit
    meta = json.loads(paths["json"].read_text())
    assert meta["status"] == "ok" and meta["rows"] == 2001
    assert meta["config"]["controller"] == "pid_fontsm" and meta["config"]["step"] == H
    assert meta["parameters"]["controller"]["K_p[1]"] == 60.0
    assert meta["parameters"]["plant"]["k_p[1]"] == 2.0e4
    assert meta["metrics"] == pytest.approx(metrics_of(gs_run))
    assert paths["png"].stat().st_size > 10_000


def test_set_overrides_reach_the_fmus(fmu_dir):
    base = run(RunSpec(stop_time=0.02), str(fmu_dir), progress=False)
    mod = run(RunSpec(stop_time=0.02, overrides={"plant.q_0[1]": 0.1, "controller.K_p[1]": 30.0,
                                                 "plant.n_substeps": 2}), str(fmu_dir), progress=False)
    assert mod.ok, mod.message
    assert mod.column("plant.q[1]")[0] == 0.1
    assert base.column("plant.q[1]")[0] != 0.1
    # the controller's law with K_p[1] = 30 reproduces the FMU output at k = 0
    law = PidFontsmLaw(dataclasses.replace(PidFontsmLaw.Params(), K_p=(30.0, 60.0)), H)
    y = law.evaluate(list(inputs_rows(mod)[0]))
    assert y[0] == mod.column("controller.tau[1]")[0]


def test_divergence_stops_cleanly_and_keeps_the_rows(fmu_dir, tmp_path):
    # M_bar far above the inertia makes TDE unstable (|I - M^-1 M_bar| > 1, appendix A7)
    res = run(RunSpec(stop_time=2.0, divergence_limit=10.0,
                      overrides={"controller.M_bar[1]": 50.0, "controller.M_bar[2]": 50.0}),
              str(fmu_dir), progress=False)
    assert res.status in ("diverged", "failed"), res.status
    assert "t = " in res.message
    assert 1 < len(res.data) < 2001
    paths = write_run(res, tmp_path, plot=False)
    df = read_csv(paths["csv"])
    assert len(df) == len(res.data)
    assert json.loads(paths["json"].read_text())["status"] == res.status


def test_an_fmu_error_mid_run_stops_cleanly_with_the_fmu_message(fmu_dir, tmp_path):
    # no master-side limit: the plant FMU itself refuses the step where its state runs away (fmi2Error),
    # and the run ends as diverged with one short line: the first state beyond the plant's bound; the FMU's
    # full log and the state go to the sidecar
    res = run(RunSpec(stop_time=2.0, divergence_limit=1e308,
                      overrides={"controller.M_bar[1]": 50.0, "controller.M_bar[2]": 50.0}),
              str(fmu_dir), progress=False)
    assert res.status == "diverged" and "\n" not in res.message and "PlantDiverged" in res.fmu_log
    assert "plant state is not finite" in res.fmu_log and "beyond the plant's bound" in res.message
    assert res.message.startswith("the plant diverged in the step from t = ") and len(res.message) < 130
    assert res.divergence is not None and abs(res.divergence["value"]) > 1e9
    k_fail = int(round(float(res.message.split("from t = ")[1].split(" s")[0]) / H))
    assert len(res.data) == k_fail + 1  # every row up to the failing step, none after
    assert np.isfinite(res.data[:, 1:]).all()
    paths = write_run(res, tmp_path, plot=False)
    assert len(read_csv(paths["csv"])) == len(res.data)


class BlockSink:
    """Keeps the blocks run() streams to it, and can ask the run to stop after the first one."""

    def __init__(self, stop=None):
        self.blocks, self.events, self.stop = [], [], stop

    def open(self, columns):
        self.events.append(("open", list(columns)))

    def write(self, block):
        assert block.dtype == np.float64
        self.blocks.append(block.copy())
        if self.stop is not None:
            self.stop.set()

    def close(self, status):
        self.events.append(("close", status))


def test_a_sink_gets_every_row_in_blocks_bit_for_bit(gs_run, fmu_dir):
    sink = BlockSink()
    res = run(RunSpec(stop_time=2.0), str(fmu_dir), progress=False, sink=sink)
    assert res.ok and res.n_rows == 2001 == gs_run.n_rows
    assert [len(b) for b in sink.blocks] == [1000, 1000, 1]
    np.testing.assert_array_equal(np.vstack(sink.blocks), gs_run.data)
    np.testing.assert_array_equal(res.data, gs_run.data[-1:])  # the last block only
    assert sink.events == [("open", gs_run.columns), ("close", "ok")]


def test_a_stop_request_ends_the_run_at_the_next_step(fmu_dir):
    import threading
    stop = threading.Event()
    sink = BlockSink(stop)
    res = run(RunSpec(stop_time=2.0), str(fmu_dir), progress=False, sink=sink, stop=stop)
    assert res.status == "interrupted" and "t = 1 s (step 1000 of 2000)" in res.message
    assert res.n_rows == 1001 and [len(b) for b in sink.blocks] == [1000, 1]
    assert np.isfinite(np.vstack(sink.blocks)).all() and sink.events[-1] == ("close", "interrupted")


def test_instances_given_to_run_are_reset_reused_and_left_alive(gs_run, fmu_dir):
    from master.fmi import FmuInstance
    plant = FmuInstance(fmu_dir / "CablePlant.fmu", "plant")
    ctrl = FmuInstance(fmu_dir / f"{gs_run.spec.controller_spec.fmu}.fmu", "controller")
    try:
        cfg = RunSpec(stop_time=2.0)
        other = run(cfg.replace(overrides={"plant.q_0[1]": 0.1}), instances=(plant, ctrl))
        again = run(cfg, instances=(plant, ctrl))
        assert other.ok and again.ok and plant._alive and ctrl._alive
        assert other.column("plant.q[1]")[0] == 0.1
        np.testing.assert_array_equal(again.data, gs_run.data)  # nothing left over from the run before
    finally:
        plant.close()
        ctrl.close()
