"""The whole loop in third-party FMI engines, compared with ``cable-cosim run --coupling jacobi``.

Engines (installed from the registry by the ``test`` extra; a test is skipped only when its
package cannot be imported at all):

- libcosim (Open Simulation Platform) through libcosimpy, on the exported SSP;
- fmpy's SSP runner (``fmpy.ssp.simulate_ssp``) on an exported SSP;
- a container FMU of the whole loop (fmu-manipulation-toolbox), run by ``fmpy.simulate_fmu``;
- a native C host compiled here with gcc, on CablePlant.fmu's shared library.

Every recorded signal of every row must agree with our master's Jacobi run within 1e-9
(in practice to the bit: same arithmetic, same ordering). docs/other_tools.md explains the
engines' exchange timing that this relies on.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import numpy as np
import pytest

from master.config import RunSpec
from master.export.container import export_container, port_name
from master.export.loop import COMPONENTS, LoopSpec, connections
from master.export.ssp import SSD_NS, export_ssp, ssp_parameters
from master.results.csv_file import read_csv

pytestmark = pytest.mark.fmu
H = 1e-3
T = 2.0
N = int(round(T / H))
TOL = 1e-9
HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]

# Parameter overrides of the compared runs: one of each component, so that the parameter
# bindings of the archive (and the container's start values) are exercised.
MIXED = {"controller.K_p[1]": 50.0, "plant.F_c[1]": 4.0, "reference.amplitude_1[2]": 0.8}
# A start at rest: every value exchanged at t_0 is 0 (plant at rest at q = 0, a reference with
# qd(0) = dqd(0) = ddqd(0) = 0: sin(t/2) - sin(t)/2), see test_fmpy_ssp_runner_*.
REST = {**{f"plant.{p}[{i}]": 0.0 for p in ("q_0", "dq_0") for i in (1, 2)},
        **{f"reference.{p}[{i}]": v for p, v in (("amplitude_1", 1.0), ("omega_1", 0.5), ("amplitude_2", -0.5),
                                                  ("omega_2", 1.0)) for i in (1, 2)}}


def _set_args(overrides):
    out = []
    for k, v in overrides.items():
        out += ["--set", f"{k}={v!r}"]
    return out


def our_jacobi_run(fmu_dir, tmp, overrides, controller="pid_fontsm", scenario="sine", tde_delay_steps=1):
    """``cable-cosim run --coupling jacobi`` through the command line; returns (columns, data) of its CSV."""
    from master.cli.main import main

    out = Path(tmp) / f"ours_{controller}_{scenario}_{tde_delay_steps}_{len(overrides)}"
    argv = ["run", "--controller", controller, "--scenario", scenario, "--stop-time", repr(T), "--step", repr(H),
            "--tde-delay-steps", str(tde_delay_steps), "--coupling", "jacobi", "--fmu-dir", str(fmu_dir),
            "--out", str(out), "--name", f"{scenario}_{controller}", "--no-plot", "--progress", "off"]
    argv += _set_args(overrides)
    assert main(argv) == 0
    df = read_csv(out / f"{scenario}_{controller}.csv")
    return list(df.columns), df.to_numpy()


def config(fmu_dir, overrides, controller="pid_fontsm", scenario="sine", tde_delay_steps=1):
    return RunSpec(controller=controller, scenario=scenario, stop_time=T, step=H, tde_delay_steps=tde_delay_steps,
                   coupling="jacobi", overrides=dict(overrides))


def differences(columns, ours, theirs: dict[str, np.ndarray], rows: slice = slice(None)):
    """{column: max |ours - theirs|} over ``rows`` of our table, for every recorded signal."""
    out = {}
    for j, c in enumerate(columns):
        if c == "time":
            continue
        a = np.asarray(theirs[c], dtype=float)
        b = ours[rows, j]
        assert a.shape == b.shape, (c, a.shape, b.shape)
        assert np.isfinite(a).all(), c
        out[c] = float(np.max(np.abs(a - b)))
    return out


def assert_agree(engine, diffs):
    worst = max(diffs, key=diffs.get)
    report = ", ".join(f"{c} {d:.2e}" for c, d in sorted(diffs.items(), key=lambda kv: -kv[1])[:5])
    print(f"\n{engine}: max |difference| over {len(diffs)} signals = {diffs[worst]:.3e} ({worst})")
    assert diffs[worst] <= TOL, f"{engine} differs from our Jacobi run: {report}"


# ------------------------------------------------------------------ archive
@pytest.fixture(scope="module")
def mixed_ssp(fmu_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("ssp") / "loop.ssp"
    from master.cli.main import main
    argv = ["export-ssp", "--controller", "pid_fontsm", "--scenario", "sine", "--stop-time", repr(T), "--step",
            repr(H), "--fmu-dir", str(fmu_dir), "--out", str(out)] + _set_args(MIXED)
    assert main(argv) == 0
    return out


@pytest.fixture(scope="module")
def mixed_ours(fmu_dir, tmp_path_factory):
    return our_jacobi_run(fmu_dir, tmp_path_factory.mktemp("ours"), MIXED)


def test_ssp_archive_is_portable_ssp_1_0(mixed_ssp, fmu_dir):
    from fmpy.ssp.ssd import read_ssd

    ssd = read_ssd(str(mixed_ssp))  # validates against the SSP 1.0 schema
    with zipfile.ZipFile(mixed_ssp) as z:
        names = set(z.namelist())
        root = ET.fromstring(z.read("SystemStructure.ssd"))
    assert ssd.version == "1.0"
    comps = {c.name: c for c in ssd.system.elements}
    assert list(comps) == list(COMPONENTS)
    spec = LoopSpec(config(fmu_dir, MIXED), fmu_dir)
    for name, comp in comps.items():
        assert comp.source == f"resources/{spec.fmus[name]}.fmu" and comp.source in names
    # names: identifiers (components, system) and FMI structured names (connectors), no hyphen or space
    import re
    assert re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", ssd.system.name)
    for comp in comps.values():
        assert re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", comp.name)
        for c in comp.connectors:
            assert re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*(\[[0-9]+\])?", c.name), c.name
    # every connection of the loop, each input fed exactly once
    got = [(c.startElement, c.startConnector, c.endElement, c.endConnector) for c in ssd.system.connections]
    assert got == connections() and len(got) == 20
    assert len({(b, bc) for _, _, b, bc in got}) == len(got)
    # every Real connector carries the FMU's unit, defined in the SSD's Units
    units = {u.get("name") for u in root.iterfind("ssd:Units/ssc:Unit", SSD_NS)}
    for conn in root.iterfind("ssd:System/ssd:Elements/ssd:Component/ssd:Connectors/ssd:Connector", SSD_NS):
        real = conn.find("ssc:Real", SSD_NS)
        assert real is not None and real.get("unit") in units, conn.get("name")
    # the run's parameter values, all of them, and the experiment with its 1 ms step
    params = ssp_parameters(mixed_ssp)
    assert params["controller.K_p[1]"] == "50.0" and params["plant.F_c[1]"] == "4.0"
    assert params["reference.amplitude_1[2]"] == "0.8" and params["reference.scenario"] == "1"
    assert params["controller.sample_period"] == "0.001" and params["tde.n_L"] == "1"
    assert len([k for k in params if k.startswith("plant.")]) == len(spec.parameters["plant"])
    exp = root.find("ssd:DefaultExperiment", SSD_NS)
    assert float(exp.get("startTime")) == 0.0 and float(exp.get("stopTime")) == T
    step = exp.find("ssd:Annotations/ssc:Annotation/osp:Algorithm/osp:FixedStepAlgorithm", SSD_NS)
    assert float(step.get("baseStepSize")) == H


@pytest.mark.parametrize("h", [H, 1e-5])
def test_ssp_archive_carries_omsimulators_fixed_step_master(fmu_dir, tmp_path, h):
    """OMSimulator's importer needs its system annotation: oms:SimulationInformation/oms:FixedStepMaster
    (schema/oms.xsd of its repository: description, stepSize and relativeTolerance, the last two
    xs:decimal, no other attribute)."""
    import re

    from fmpy.ssp.ssd import read_ssd

    ssp = export_ssp(RunSpec(step=h, stop_time=10 * h), tmp_path / "loop.ssp", fmu_dir)
    read_ssd(str(ssp))  # still valid SSP 1.0
    with zipfile.ZipFile(ssp) as z:
        root = ET.fromstring(z.read("SystemStructure.ssd"))
    anns = root.findall("ssd:System/ssd:Annotations/ssc:Annotation", SSD_NS)
    assert [a.get("type") for a in anns] == ["org.openmodelica"]
    info = anns[0].findall("oms:Annotations/oms:SimulationInformation", SSD_NS)
    assert len(info) == 1 and [c.tag for c in info[0]] == [f"{{{SSD_NS['oms']}}}FixedStepMaster"]
    master = info[0][0]
    assert set(master.attrib) == {"description", "stepSize", "relativeTolerance"}
    decimal = r"[+-]?([0-9]+(\.[0-9]*)?|\.[0-9]+)"
    assert re.fullmatch(decimal, master.get("stepSize")) and re.fullmatch(decimal, master.get("relativeTolerance"))
    assert float(master.get("stepSize")) == h


# ----------------------------------------------------------------- libcosim
def run_libcosim(ssp: Path, columns: list[str]) -> dict[str, np.ndarray]:
    """Load the SSP in libcosim, run N steps, return every recorded signal at t_0 ... t_N."""
    pytest.importorskip("libcosimpy", reason="libcosimpy (libcosim) cannot be installed here")
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    log_output_level(CosimLogLevel.WARNING)
    ex = CosimExecution.from_ssp_file(str(ssp))  # step size from the archive's OSP annotation
    observer = CosimObserver.create_time_series(N + 10)
    ex.add_observer(observer)
    index = {s.name.decode(): s.index for s in ex.slave_infos()}
    assert set(index) == set(COMPONENTS)
    refs = {}
    for c in columns:
        if c == "time":
            continue
        comp, var = c.split(".", 1)
        vrs = {v.name.decode(): v.reference for v in ex.slave_variables(index[comp])}
        refs[c] = (index[comp], vrs[var])
        assert observer.start_time_series(index[comp], vrs[var], CosimVariableType.REAL)
    assert ex.step(N), "libcosim: step failed"
    out = {}
    for c, (i, vr) in refs.items():
        # libcosimpy 0.0.6 trims a result by its number of zero step numbers, so step 0 (the values after
        # initialization) is asked for with one more sample and the steps 1..N separately
        _, steps0, values0 = observer.time_series_real_samples(i, vr, 0, 2)
        times, steps, values = observer.time_series_real_samples(i, vr, 1, N)
        assert steps0[0] == 0 and list(steps) == list(range(1, N + 1)), c
        assert times[-1] == N * 1_000_000  # libcosim's clock: integer nanoseconds
        out[c] = np.array([values0[0]] + list(values))
    return out


def test_libcosim_runs_the_ssp_like_our_jacobi_master(mixed_ssp, mixed_ours):
    """libcosim's fixed-step algorithm: initialization iterations (initial exchange), then per step
    set inputs / doStep / get outputs for every FMU in parallel and transfer afterwards: Jacobi."""
    columns, ours = mixed_ours
    theirs = run_libcosim(mixed_ssp, columns)
    diffs = differences(columns, ours, theirs)
    # the timing itself, on the first rows: tau_0 from the initial exchange is applied twice
    tau = theirs["controller.tau[1]"]
    assert tau[0] == tau[1] != 0.0 and tau[2] != tau[1]
    assert theirs["tde.ddq_delayed[1]"][1] == 0.0 != theirs["tde.ddq_delayed[1]"][2]
    assert_agree("libcosim", diffs)


def test_libcosim_with_an_overridden_plant_initial_state(fmu_dir, tmp_path):
    """libcosim reads outputs in initialization mode: the plant's must follow its initial-state parameters."""
    from master.cli.main import main

    overrides = {"plant.q_0[1]": 0.1, "plant.dq_0[2]": 0.5}
    ssp = tmp_path / "loop.ssp"
    argv = ["export-ssp", "--controller", "pid_fontsm", "--scenario", "sine", "--stop-time", repr(T), "--step",
            repr(H), "--fmu-dir", str(fmu_dir), "--out", str(ssp)] + _set_args(overrides)
    assert main(argv) == 0
    columns, ours = our_jacobi_run(fmu_dir, tmp_path, overrides)
    theirs = run_libcosim(ssp, columns)
    assert theirs["plant.q[1]"][0] == 0.1
    assert_agree("libcosim, overridden initial state", differences(columns, ours, theirs))


# -------------------------------------------------------------- fmpy's SSP runner
def run_fmpy_ssp(ssp: Path) -> np.ndarray:
    from fmpy.ssp.simulation import simulate_ssp
    from fmpy.ssp.ssd import Parameter, ParameterSet

    # simulate_ssp does not apply the SSD's parameter bindings itself: pass them
    ps = ParameterSet(name="bindings", parameters=[Parameter(name=k, value=v) for k, v in ssp_parameters(ssp).items()])
    result = simulate_ssp(str(ssp), start_time=0.0, stop_time=T, step_size=H, parameter_set=ps)
    assert len(result) >= N  # its clock accumulates t += h: 2000 or 2001 steps for 2 s
    return result


def test_fmpy_ssp_runner_matches_on_a_start_at_rest(fmu_dir, tmp_path):
    """fmpy's runner is a plain Jacobi loop without an initial exchange: every connection starts at 0.0.

    Row i of its result holds the outputs after its step at t_i, that is our row i + 1. With a
    start at rest, the values an initial exchange would deliver are 0 too, and the runs agree.
    """
    cfg = config(fmu_dir, REST)
    ssp = export_ssp(cfg, tmp_path / "rest.ssp", fmu_dir)
    columns, ours = our_jacobi_run(fmu_dir, tmp_path, REST)
    exchanged = [c for c in columns if c.startswith(("reference.", "tde.", "controller.tau["))
                 or c in ("plant.q[1]", "plant.q[2]", "plant.dq[1]", "plant.dq[2]")]
    assert not ours[0, [columns.index(c) for c in exchanged]].any()  # everything exchanged at t_0 is 0
    result = run_fmpy_ssp(ssp)
    theirs = {c: result[c][:N] for c in columns if c != "time"}
    assert_agree("fmpy.ssp.simulate_ssp", differences(columns, ours, theirs, rows=slice(1, N + 1)))


def test_fmpy_ssp_runner_starts_every_connection_at_zero(mixed_ssp, mixed_ours):
    """On the default start (q(0) = -5 deg, dq(0) = 60 deg/s) fmpy's runner is another experiment:
    its first step runs on zero inputs. Pin down exactly what it does (documented in docs/other_tools.md)."""
    columns, ours = mixed_ours
    r = run_fmpy_ssp(mixed_ssp)
    # the controller's first sample was all zeros, so its output after the first step is law(0) = 0
    assert r["controller.tau[1]"][0] == 0.0 and ours[1, columns.index("controller.tau[1]")] != 0.0
    # the TDE buffer's first sample was dq = 0: its next output is dq(t_1) / h, a spike
    assert r["tde.ddq_delayed[1]"][1] == r["plant.dq[1]"][0] / H
    # and the runs then differ by far more than the tolerance
    assert np.max(np.abs(r["plant.q[1]"][:N] - ours[1:, columns.index("plant.q[1]")])) > 1e-4


# ------------------------------------------------------------- container FMU
@pytest.mark.parametrize("mt", [False, True], ids=["mono-thread", "multi-thread"])
def test_container_fmu_of_the_loop_runs_in_fmpy_like_our_jacobi_master(fmu_dir, tmp_path, mixed_ours, mt, capsys):
    """The container steps its FMUs in parallel mode: set inputs, doStep, get outputs, for all (Jacobi),
    after initializing them in link order and propagating the initial outputs (initial exchange)."""
    pytest.importorskip("fmu_manipulation_toolbox", reason="fmu-manipulation-toolbox cannot be installed here")
    from fmpy import simulate_fmu
    from fmpy.validation import validate_fmu

    from master.cli.main import main

    out = tmp_path / "loop.fmu"
    argv = ["export-container", "--stop-time", repr(T), "--step", repr(H), "--fmu-dir", str(fmu_dir),
            "--out", str(out)] + (["--mt"] if mt else []) + _set_args(MIXED)
    assert main(argv) == 0
    err = capsys.readouterr().err.splitlines()
    assert not [line for line in err if line.startswith("Loop of links")]  # the toolbox's lines, explained once:
    toolbox = [line for line in err if line.startswith("fmu-manipulation-toolbox: ")]
    assert len(toolbox) == 1 and "loops of links through tde.fmu and controller.fmu are cut for the container's " \
        "initialization, as expected" in toolbox[0], err
    assert validate_fmu(str(out)) == []
    columns, ours = mixed_ours
    outputs = {c: port_name(*c.split(".", 1)) for c in columns if c != "time"}
    r = simulate_fmu(str(out), stop_time=T, step_size=H, output_interval=H, output=list(outputs.values()))
    assert len(r) == N + 1
    np.testing.assert_allclose(r["time"], ours[:, 0], rtol=0, atol=1e-12)
    theirs = {c: r[name] for c, name in outputs.items()}
    assert_agree(f"container FMU ({'multi' if mt else 'mono'}-thread)", differences(columns, ours, theirs))


def test_container_with_a_longer_tde_delay_and_another_controller(fmu_dir, tmp_path):
    """n_L = 3 and the TDE-SMC law on the triangle: the TdeDelay FMU's ring buffer and the scenario switch."""
    pytest.importorskip("fmu_manipulation_toolbox", reason="fmu-manipulation-toolbox cannot be installed here")
    from fmpy import simulate_fmu

    overrides = {"reference.period[1]": 4.0}
    cfg = config(fmu_dir, overrides, controller="tde_smc", scenario="triangle", tde_delay_steps=3)
    path = export_container(cfg, tmp_path / "loop_tde_smc.fmu", fmu_dir)
    columns, ours = our_jacobi_run(fmu_dir, tmp_path, overrides, "tde_smc", "triangle", 3)
    outputs = {c: port_name(*c.split(".", 1)) for c in columns if c != "time"}
    r = simulate_fmu(str(path), stop_time=T, step_size=H, output_interval=H, output=list(outputs.values()))
    assert_agree("container FMU (tde_smc, triangle, n_L = 3)",
                 differences(columns, ours, {c: r[n] for c, n in outputs.items()}))


# -------------------------------------------------------------- native host
@pytest.fixture(scope="module")
def native_host(tmp_path_factory):
    gcc = shutil.which("gcc")
    if gcc is None:  # pragma: no cover - gcc is part of the project's machines
        pytest.skip("gcc is not installed")
    exe = tmp_path_factory.mktemp("native") / "native_host"
    proc = subprocess.run([gcc, "-O1", "-Wall", "-Wextra", "-Werror", "-o", str(exe), str(HERE / "native_host.c"),
                           "-ldl"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    return exe


def env_from_cli() -> dict[str, str]:
    """The variables that ``cable-cosim env`` prints for this installation."""
    proc = subprocess.run([sys.executable, "-m", "master.cli", "env", "--format", "plain"], capture_output=True,
                          text=True, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    env = dict(line.split("=", 1) for line in proc.stdout.splitlines() if "=" in line)
    assert {"LD_PRELOAD", "PYTHONHOME", "PYTHONPATH"} <= set(env), proc.stdout
    return env


def _plant_call(fmu_dir, tmp, torque, n_steps):
    from fmpy import read_model_description

    fmu = fmu_dir / "CablePlant.fmu"
    unzip = tmp / "CablePlant"
    with zipfile.ZipFile(fmu) as z:
        z.extractall(unzip)
    md = read_model_description(str(fmu), validate=False)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    args = [str(unzip / "binaries" / "linux64" / "CablePlant.so"), md.guid, (unzip / "resources").as_uri(),
            str(n_steps), repr(H), f"{vr['tau[1]']}={torque[0]!r},{vr['tau[2]']}={torque[1]!r}",
            f"{vr['q[1]']},{vr['q[2]']}"]
    return md, vr, args


def fmpy_plant_q(fmu_dir, md, vr, torque, n_steps):
    """The same experiment through fmpy: instantiate, set the torque in initialization mode, step at t_k = k h."""
    from fmpy import extract
    from fmpy.fmi2 import FMU2Slave

    unzip = extract(str(fmu_dir / "CablePlant.fmu"))
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier="CablePlant", instanceName="fmpy")
    try:
        fmu.instantiate()
        fmu.setupExperiment(startTime=0.0, stopTime=n_steps * H)
        fmu.enterInitializationMode()
        fmu.setReal([vr["tau[1]"], vr["tau[2]"]], list(torque))
        fmu.exitInitializationMode()
        rows = []
        for k in range(n_steps + 1):
            rows.append(fmu.getReal([vr["q[1]"], vr["q[2]"]]))
            if k < n_steps:
                fmu.doStep(currentCommunicationPoint=k * H, communicationStepSize=H)
        fmu.terminate()
        fmu.freeInstance()
    finally:
        shutil.rmtree(unzip, ignore_errors=True)
    return np.array(rows)


def test_native_c_host_steps_the_plant_like_fmpy(fmu_dir, tmp_path, native_host):
    torque, n_steps = (25.0, -10.0), 500
    md, vr, args = _plant_call(fmu_dir, tmp_path, torque, n_steps)
    env = {"PATH": os.environ.get("PATH", "/usr/bin:/bin"), **env_from_cli()}
    proc = subprocess.run([str(native_host)] + args, capture_output=True, text=True, env=env, timeout=120)
    assert proc.returncode == 0, proc.stderr
    rows = np.array([[float(x) for x in line.split()] for line in proc.stdout.splitlines()])
    assert rows.shape == (n_steps + 1, 4)
    np.testing.assert_array_equal(rows[:, 0], np.arange(n_steps + 1))
    q_native = rows[:, 2:]
    q_fmpy = fmpy_plant_q(fmu_dir, md, vr, torque, n_steps)
    diff = float(np.max(np.abs(q_native - q_fmpy)))
    print(f"\nnative C host vs fmpy: max |q difference| over {n_steps} steps = {diff:.3e}")
    assert diff <= TOL
    assert abs(q_native[-1, 0] - q_native[0, 0]) > 1e-3  # it did move


def test_native_host_needs_libpython_preloaded(fmu_dir, tmp_path, native_host):
    """Without LD_PRELOAD the FMU's binary cannot even be loaded: it expects the Python C API in the process."""
    _, _, args = _plant_call(fmu_dir, tmp_path, (0.0, 0.0), 2)
    env = {k: v for k, v in env_from_cli().items() if k != "LD_PRELOAD"}
    env["PATH"] = os.environ.get("PATH", "/usr/bin:/bin")
    proc = subprocess.run([str(native_host)] + args, capture_output=True, text=True, env=env, timeout=60)
    assert proc.returncode == 3
    assert "undefined symbol: Py" in proc.stderr or "undefined symbol: _Py" in proc.stderr


def test_native_host_gets_python_errors_through_the_fmi_logger(fmu_dir, tmp_path, native_host):
    """An error inside the Python model reaches a native host as fmi2DoStep returning fmi2Error plus a log
    message with status Error and the logStatusError category, naming the variable (no crash, no NULL
    category)."""
    _, _, args = _plant_call(fmu_dir, tmp_path, (float("nan"), 0.0), 3)
    env = {"PATH": os.environ.get("PATH", "/usr/bin:/bin"), **env_from_cli()}
    proc = subprocess.run([str(native_host)] + args, capture_output=True, text=True, env=env, timeout=60)
    assert proc.returncode == 4, proc.stdout + proc.stderr
    assert "[Error] native logStatusError" in proc.stderr and "tau" in proc.stderr
    assert "fmi2DoStep returned Error" in proc.stderr
    assert len(proc.stdout.splitlines()) == 1  # the values at t_0, then the failed step


def test_env_command_can_run_the_host(fmu_dir, tmp_path, native_host):
    """``cable-cosim env -- HOST ARGS`` runs a native host with the environment already set."""
    _, _, args = _plant_call(fmu_dir, tmp_path, (1.0, 1.0), 3)
    env = {"PATH": os.environ.get("PATH", "/usr/bin:/bin")}
    proc = subprocess.run([sys.executable, "-m", "master.cli", "env", "--", str(native_host)] + args,
                          capture_output=True, text=True, cwd=ROOT, env=env, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert len(proc.stdout.splitlines()) == 4


# ------------------------------------------- the master-side signals as FMUs
def _instance(fmu_dir, name):
    from master.fmi import FmuInstance
    return FmuInstance(fmu_dir / f"{name}.fmu", name.lower())


def _synthetic(k):
    """dq_k and tau_k of a made-up run (distinct values per k and joint)."""
    return (0.1 * k * k - 0.3, -0.7 * k + 0.2), (10.0 * k + 1.0, 5.0 - k)


@pytest.mark.parametrize("n", [1, 3])
def test_tde_delay_fmu_gives_the_masters_tde_signals_in_gauss_seidel_order(fmu_dir, n):
    """Set dq(t_k), read: exactly TdeBuffer's delayed(k), as our master computes it; then tau_k and the step."""
    from signal_fmu.tde_buffer import TdeBuffer

    inst = _instance(fmu_dir, "TdeDelay")
    try:
        inst.initialize(0.0, 1.0, {"n_L": n, "sample_period": H})
        dq_in, tau_in = inst.real_port(["dq[1]", "dq[2]"]), inst.real_port(["tau[1]", "tau[2]"])
        out = inst.real_port(["tau_delayed[1]", "tau_delayed[2]", "ddq_delayed[1]", "ddq_delayed[2]"])
        buf = TdeBuffer(n, H)
        for k in range(12):
            dq, tau = _synthetic(k)
            buf.push_dq(k, *dq)
            dq_in.values[:] = dq
            dq_in.write()
            assert tuple(out.read()) == buf.delayed(k), k
            assert tuple(out.read()) == buf.delayed(k)  # reading again changes nothing
            buf.push_tau(k, *tau)
            tau_in.values[:] = tau
            tau_in.write()
            inst.do_step(k * H, H)
    finally:
        inst.close()


def test_tde_delay_fmu_holds_its_outputs_until_new_inputs_are_set(fmu_dir):
    """A Jacobi master reads after the step: delayed(k), held; new inputs then start sample k + 1."""
    from signal_fmu.tde_buffer import TdeBuffer

    inst = _instance(fmu_dir, "TdeDelay")
    try:
        inst.initialize(0.0, 1.0, {})  # n_L = 1, h = 1 ms by default
        port = inst.real_port(["tau[1]", "tau[2]", "dq[1]", "dq[2]"])
        out = inst.real_port(["tau_delayed[1]", "tau_delayed[2]", "ddq_delayed[1]", "ddq_delayed[2]"])
        assert not out.read().any()  # no sample yet: the rest history
        buf = TdeBuffer(1, H)
        for k in range(6):
            dq, tau = _synthetic(k)
            port.values[:] = (*tau, *dq)
            port.write()
            inst.do_step(k * H, H)
            buf.push_dq(k, *dq)
            buf.push_tau(k, *tau)
            assert tuple(out.read()) == buf.delayed(k)  # after the step at t_k: delayed(k)
        dq, tau = _synthetic(6)
        port.values[:] = (*tau, *dq)
        port.write()
        buf.push_dq(6, *dq)
        assert tuple(out.read()) == buf.delayed(6)  # new inputs: the next sample, direct feedthrough of dq
    finally:
        inst.close()


def test_tde_delay_fmu_declares_its_true_feedthrough(fmu_dir):
    with zipfile.ZipFile(fmu_dir / "TdeDelay.fmu") as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
    names = {str(i + 1): sv.get("name") for i, sv in enumerate(root.find("ModelVariables"))}
    deps = {names[u.get("index")]: sorted(names[d] for d in u.get("dependencies").split())
            for u in root.find("ModelStructure/Outputs")}
    # setting dq[i] starts the next sample of joint i: both of its delayed signals move on
    assert deps == {"tau_delayed[1]": ["dq[1]"], "tau_delayed[2]": ["dq[2]"], "ddq_delayed[1]": ["dq[1]"],
                    "ddq_delayed[2]": ["dq[2]"]}


def test_tde_delay_fmu_rejects_a_bad_delay_a_foreign_step_and_non_finite_inputs(fmu_dir):
    from master.fmi import FmuError

    inst = _instance(fmu_dir, "TdeDelay")
    try:
        with pytest.raises(FmuError, match=r"TdeDelay parameter n_L = 0 is not allowed: must be an integer >= 1"):
            inst.initialize(0.0, 1.0, {"n_L": 0})
    finally:
        inst.close()
    inst = _instance(fmu_dir, "TdeDelay")
    try:
        with pytest.raises(FmuError, match=r"TdeDelay parameter sample_period = -0.001 is not allowed"):
            inst.initialize(0.0, 1.0, {"sample_period": -1e-3})
    finally:
        inst.close()
    inst = _instance(fmu_dir, "TdeDelay")
    try:
        inst.initialize(0.0, 1.0, {})
        with pytest.raises(FmuError, match=r"communication step 0.0015 s differs from the TDE buffer's sample_period"):
            inst.do_step(0.0, 0.0015)
    finally:
        inst.close()
    inst = _instance(fmu_dir, "TdeDelay")
    try:
        inst.initialize(0.0, 1.0, {})
        port = inst.real_port(["dq[2]"])
        port.values[0] = float("inf")
        port.write()
        with pytest.raises(FmuError, match=r"input dq\[2\] = inf is not allowed: inputs must be finite"):
            inst.do_step(0.0, H)
    finally:
        inst.close()


CLOCKS = {
    "ours (t_k = k h)": lambda k: (k * H, H),
    "libcosim (integer ns)": lambda k: (k * 1_000_000 / 1e9, (k + 1) * 1_000_000 / 1e9 - k * 1_000_000 / 1e9),
}


@pytest.mark.parametrize("clock", list(CLOCKS) + ["fmpy SSP (t += h)"])
@pytest.mark.parametrize("scenario", ["sine", "triangle"])
def test_reference_fmu_outputs_the_masters_reference_bit_for_bit(fmu_dir, scenario, clock):
    """Whatever the importer's time bookkeeping, the Reference FMU's values are those of the master's grid."""
    from fmu_support.paramspec import replace_flat
    from signal_fmu.reference import REFERENCE_OUTPUTS, SCENARIO_CODES, SCENARIOS

    overrides = {"sine": {"amplitude_2[1]": 0.5}, "triangle": {"period[2]": 4.0, "phase[1]": 0.1}}[scenario]
    ref = replace_flat(SCENARIOS[scenario](), overrides, "reference")
    n = 3000
    expected = ref.evaluate(np.arange(n + 1, dtype=float) * H)
    inst = _instance(fmu_dir, "Reference")
    try:
        inst.initialize(0.0, n * H, {"scenario": SCENARIO_CODES[scenario], **overrides})
        out = inst.real_port(list(REFERENCE_OUTPUTS))
        got = [out.read().copy()]
        t_acc = 0.0
        for k in range(n):
            if clock == "fmpy SSP (t += h)":
                t, h = t_acc, H
                t_acc += H
            else:
                t, h = CLOCKS[clock](k)
            inst.do_step(t, h)
            got.append(out.read().copy())
        np.testing.assert_array_equal(np.array(got), expected)
    finally:
        inst.close()


def test_reference_fmu_initial_outputs_follow_the_parameters_and_bad_ones_are_named(fmu_dir):
    """In initialization mode (where libcosim reads them) the outputs already follow the parameters set."""
    from master.fmi import FmuError

    inst = _instance(fmu_dir, "Reference")
    try:
        fmu = inst.fmu
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        dqd = inst.vr("dqd[1]")
        assert fmu.getReal([dqd])[0] == pytest.approx(7 * np.pi / 24)  # sine: dqd(0) = 7 pi / 24
        fmu.setInteger([inst.vr("scenario")], [2])
        assert fmu.getReal([dqd])[0] == 0.5  # triangle: +4 A / P
        fmu.setReal([inst.vr("period[1]")], [2.0])
        assert fmu.getReal([dqd])[0] == 2.0
    finally:
        inst.close()
    inst = _instance(fmu_dir, "Reference")
    try:
        with pytest.raises(FmuError,
                           match=r"reference parameter scenario = 3 is not allowed: must be one of 1 \(sine\)"):
            inst.initialize(0.0, 1.0, {"scenario": 3})
    finally:
        inst.close()
