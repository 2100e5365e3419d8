"""The whole loop in ecos (``ecospy``, the Ecos-platform co-simulation engine), FMI 3.0 and FMI 2.0 FMUs,
compared with our master's ``--coupling jacobi`` run.

ecos 0.7.2 (its C++ library inside the wheel, FMUs loaded by fmi4c) steps every FMU with a fixed-step
algorithm: per step, for each FMU, apply the inputs set since the last step, ``doStep(t, h)`` with
``t += h``, read the outputs; then copy every connection's source value to its sink, and for every FMU
set those inputs and read its outputs once more. Every FMU steps on the outputs of the previous step:
the Jacobi coupling. FMI 3.0 FMUs are instantiated with ``eventModeUsed = fmi3False`` (Step Mode only)
and stepped with ``noSetFMUStatePriorToCurrentPoint = fmi3True``; ecos checks none of the statuses.

- FMI 2.0, ecos's own connections: every signal bit for bit (0.0). The second read after the sets
  shows a direct-feedthrough output (controller, TdeDelay) computed from the inputs just set, the value
  the next step commits: ecos's row k of those outputs is our row k + 1.
- FMI 3.0, ecos's own connections: the second read is a get after a set in Step Mode, which FMI 3.0
  does not allow ("Calling fmi3Get{VariableType} is not allowed after fmi3Set{VariableType} without
  calling fmi3DoStep in between", section 4.2.1). Our FMUs refuse it with fmi3Error and end in
  Terminated right after initialization; ecos goes on without noticing, and the loop stays frozen at
  its initial values. The test pins that down.
- FMI 3.0, the same FMUs stepped by ecos with the connections copied by a listener between steps
  (ecos's get_real/set_real: read after the step, applied before the next doStep, as Step Mode allows):
  every signal bit for bit (0.0), the same rows as ours.

docs/other_tools.md ("ecos (ecospy)") gives the measurements. ecos's own CSV writer prints 6 decimals
(``std::to_string``), so the values are read through the simulation's get_real after every step.
"""
from __future__ import annotations

import contextlib
import ctypes
import os
import platform
import sys
from collections.abc import Iterator
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

from master.config import RunSpec
from master.cosim import run
from master.export.loop import LoopSpec, connections, recorded_signals
from tests.integration.fmi3_driver import ERROR, OK, Raw3

pytestmark = pytest.mark.fmu
H = 1e-3
T = 2.0
N = int(round(T / H))
# The paper's loop: the proposed controller with Table 1's values, and TDE-SMC with a longer TDE delay and
# parameter values of every other component set through ecos's parameter set.
CASES = {
    "pid_fontsm": dict(controller="pid_fontsm"),
    "tde_smc_n_L_3": dict(controller="tde_smc", tde_delay_steps=3,
                          overrides={"plant.F_c[1]": 4.0, "reference.amplitude_1[2]": 0.8}),
}
# outputs that depend on inputs of their own FMU (ModelStructure): ecos's second read shows them one step early
FEEDTHROUGH = ("tde.", "controller.")


def load_ecospy() -> ModuleType:
    """ecospy with its native library loaded.

    ``libecosc.so`` needs oneTBB's ``libtbb.so.12``, which the wheel does not carry; the ``tbb``
    distribution installs it into the environment's ``lib/``, off the loader's search path, so it is
    loaded first, globally. Importing ecospy puts its binaries folder first on PATH; PATH is restored.
    """
    if sys.platform != "linux" or platform.machine() != "x86_64":
        pytest.skip("the suite runs ecospy's x86_64 Linux binaries only")
    from importlib.metadata import files

    tbb = [f for f in files("tbb") or [] if f.name == "libtbb.so.12"]
    assert tbb, "the tbb distribution has no libtbb.so.12"
    ctypes.CDLL(str(tbb[0].locate()), mode=ctypes.RTLD_GLOBAL)
    path = os.environ.get("PATH")
    try:
        import ecospy
    finally:
        if path is not None:
            os.environ["PATH"] = path
    return ecospy


def ident(component: str, variable: str) -> str:
    """An ecos variable identifier: ``instance::variable``."""
    return f"{component}::{variable}"


def spec_of(case: str, fmi_version: int) -> RunSpec:
    kw = dict(CASES[case])
    return RunSpec(scenario="sine", stop_time=T, step=H, coupling="jacobi", fmi_version=fmi_version,
                   controller=kw.pop("controller"), tde_delay_steps=kw.pop("tde_delay_steps", 1),
                   overrides=dict(kw.pop("overrides", {})))


def ours(spec: RunSpec, folder: Path) -> tuple[list[str], np.ndarray]:
    """Our master's run of ``spec`` on the FMUs of ``folder``: (columns, table)."""
    paths = {m: folder / f"{m}.fmu" for m in ("CablePlant", spec.controller_spec.fmu)}
    r = run(spec, fmu_paths=paths, progress=False)
    assert r.ok, r.message
    return list(r.columns), r.data


@contextlib.contextmanager
def ecos_loop(ecospy: ModuleType, loop: LoopSpec, folder: Path, *, connect: bool,
              initial_inputs: dict[str, float] | None = None, ssp: Path | None = None) -> Iterator[object]:
    """An ecos simulation of the loop's four FMUs (step H), every parameter value of the run in its parameter
    set ``loop.stem`` (with ``initial_inputs``, applied in Initialization Mode too); with ecos's connections
    when ``connect``. ``ssp``: loaded from that archive instead (its connections and parameter bindings).
    Freed on exit."""
    if ssp is not None:
        with ecospy.EcosSimulation(ssp_path=str(ssp), step_size=H) as sim:
            yield sim
        return
    params: dict[str, float | int] = {ident(c, k): v for c, values in loop.parameters.items()
                                      for k, v in values.items()}
    params.update(initial_inputs or {})
    with ecospy.EcosSimulationStructure() as ss:
        for comp, mid in loop.fmus.items():
            ss.add_model(comp, str(folder / f"{mid}.fmu"))
        if connect:
            for a, av, b, bv in connections():
                ss.make_real_connection(ident(a, av), ident(b, bv))
        ss.add_parameter_set(loop.stem, params)
        with ecospy.EcosSimulation(structure=ss, step_size=H) as sim:
            yield sim


def run_ecos(ecospy: ModuleType, loop: LoopSpec, folder: Path, *, connect: bool, n_steps: int = N,
             ssp: Path | None = None) -> dict[str, np.ndarray]:
    """The loop in ecos for ``n_steps``; every recorded signal (and ``time``) read after initialization and
    after every step.

    ``connect``: ecos's own connections (or those of ``ssp``, an archive of ``cable-cosim export-ssp``).
    Otherwise a listener copies every connection's source value to its sink after every step (set_real:
    applied right before the next doStep), and the controller is given, in Initialization Mode, the values
    its sources have after an initialization of the same FMUs (a first simulation, only initialized): the
    initial exchange that ecos's own connections make there.
    """
    signals = [ident(c, v) for c, v in recorded_signals(loop)]
    initial: dict[str, float] = {}
    if not connect:
        with ecos_loop(ecospy, loop, folder, connect=False) as first:
            assert first.init(parameter_set=loop.stem)
            initial = {ident(b, bv): first.get_real(ident(a, av)) for a, av, b, bv in connections()
                       if b == "controller"}
            first.terminate()
    rows: list[list[float]] = []
    with ecos_loop(ecospy, loop, folder, connect=connect, initial_inputs=initial, ssp=ssp) as sim:

        def after_step() -> None:
            rows.append([sim.get_time()] + [sim.get_real(s) for s in signals])
            if not connect:
                values = [sim.get_real(ident(a, av)) for a, av, _, _ in connections()]
                for (_, _, b, bv), value in zip(connections(), values):
                    sim.set_real(ident(b, bv), value)

        class Recorder(ecospy.SimulationListener):
            def post(self, info: object) -> None:
                after_step()

        sim.add_listener("recorder", Recorder())
        assert sim.init(parameter_set=loop.stem)
        after_step()
        assert sim.step(n_steps) == pytest.approx(n_steps * H, abs=1e-9)
        sim.terminate()
    table = np.array(rows)
    assert table.shape == (n_steps + 1, len(signals) + 1)
    return {"time": table[:, 0], **{s.replace("::", "."): table[:, j + 1] for j, s in enumerate(signals)}}


def max_differences(columns: list[str], table: np.ndarray, theirs: dict[str, np.ndarray],
                    shift: tuple[str, ...] = ()) -> dict[str, float]:
    """{signal: max |ours - theirs|} over every row; a signal whose name starts with one of ``shift`` is
    compared as their row k with our row k + 1 (k < N)."""
    out = {}
    for j, c in enumerate(columns):
        if c == "time":
            continue
        a = theirs[c]
        assert np.isfinite(a).all(), c
        out[c] = float(np.max(np.abs(a[:-1] - table[1:, j]) if c.startswith(shift) else np.abs(a - table[:, j])))
    return out


def assert_bit_for_bit(engine: str, diffs: dict[str, float]) -> None:
    worst = max(diffs, key=lambda c: diffs[c])
    print(f"\n{engine}: max |difference| over {len(diffs)} signals = {diffs[worst]:.3e} ({worst})")
    assert diffs[worst] == 0.0, {c: d for c, d in diffs.items() if d}


@pytest.fixture(scope="module")
def ecospy_module() -> ModuleType:
    return load_ecospy()


# ----------------------------------------------------------------- FMI 3.0
@pytest.mark.parametrize("case", list(CASES))
def test_ecos_steps_our_fmi3_fmus_in_step_mode_like_our_jacobi_master(ecospy_module, fmu3_dir, case):
    """Exchange between steps, every FMU in Step Mode (ecos never enters Event Mode): each sampled-data FMU
    takes its sample at the step from the inputs present, the Jacobi timing, to the bit."""
    spec = spec_of(case, 3)
    loop = LoopSpec(spec, fmu3_dir)
    theirs = run_ecos(ecospy_module, loop, fmu3_dir, connect=False)
    columns, table = ours(spec, fmu3_dir)
    # ecos's clock accumulates t += h; the FMUs' communication grid makes that immaterial
    assert np.max(np.abs(theirs["time"] - table[:, 0])) < 1e-12
    # the Jacobi timing itself: tau_0 of the initial exchange is applied over the first two steps
    tau = theirs["controller.tau[1]"]
    assert tau[0] == tau[1] != 0.0 and tau[2] != tau[1]
    assert_bit_for_bit(f"ecos, FMI 3.0, {case}", max_differences(columns, table, theirs))
    if case == "pid_fontsm":  # the comparison tells the couplings apart
        gs_columns, gs = ours(spec.replace(coupling="gauss-seidel"), fmu3_dir)
        j = gs_columns.index("plant.q[1]")
        assert np.max(np.abs(theirs["plant.q[1]"] - gs[:, j])) > 1e-4


def test_ecos_own_connections_get_after_set_in_step_mode_and_the_loop_stays_frozen(ecospy_module, fmu3_dir):
    """With ecos's connections, ecos sets the transferred inputs and reads the outputs again, in Step Mode,
    right after fmi3ExitInitializationMode: our FMUs refuse the get (fmi3Error, Terminated), ecos ignores the
    status, and every later fmi3DoStep is refused too. ecos still reports success."""
    spec = spec_of("pid_fontsm", 3)
    loop = LoopSpec(spec, fmu3_dir)
    theirs = run_ecos(ecospy_module, loop, fmu3_dir, connect=True, n_steps=20)
    q_0 = loop.parameters["plant"]["q_0[1]"]
    assert np.all(theirs["plant.q[1]"] == q_0)  # the plant never moved
    assert np.ptp(theirs["controller.tau[1]"]) == 0.0 and np.ptp(theirs["reference.qd[1]"]) > 0  # Reference has
    # no input: nothing is set on it, and it runs

    # the same calls on the plant alone, with our logger: what ecos does after fmi3ExitInitializationMode
    raw = Raw3(fmu3_dir / "CablePlant.fmu")
    try:
        assert raw.instantiate(event_mode=False)  # ecos: eventModeUsed = fmi3False
        raw.init(stop=None, start_values={})
        assert raw.get(["q[1]"]) == (OK, [q_0])  # outputs after initialization
        assert raw.set(["tau[1]", "tau[2]"], [1.0, 2.0]) == OK  # the transferred inputs
        assert raw.get(["q[1]"])[0] == ERROR  # read again before any fmi3DoStep
        assert "after an fmi3Set call without fmi3DoStep in between is not allowed in Step Mode" in raw.errors()[-1][2]
        assert raw.step(0.0, H)[0] == ERROR and "not allowed in Terminated" in raw.errors()[-1][2]
    finally:
        raw.free()


# ----------------------------------------------------------------- FMI 2.0
@pytest.mark.parametrize("case", list(CASES))
def test_ecos_runs_the_fmi2_loop_with_its_own_connections_like_our_jacobi_master(ecospy_module, fmu_dir, case):
    """ecos's fixed-step algorithm and connections, FMI 2.0: Jacobi to the bit. Its second read after the sets
    shows the controller's and TdeDelay's outputs computed from the inputs just set: our next row."""
    spec = spec_of(case, 2)
    loop = LoopSpec(spec, fmu_dir)
    theirs = run_ecos(ecospy_module, loop, fmu_dir, connect=True)
    columns, table = ours(spec, fmu_dir)
    assert np.max(np.abs(theirs["time"] - table[:, 0])) < 1e-12
    diffs = max_differences(columns, table, theirs, shift=FEEDTHROUGH)
    assert_bit_for_bit(f"ecos, FMI 2.0, {case}", diffs)
    # the shift is real: on the same rows the controller's torque differs
    j = columns.index("controller.tau[1]")
    assert np.max(np.abs(theirs["controller.tau[1]"] - table[:, j])) > 1.0


def test_ecos_runs_the_exported_ssp_like_our_jacobi_master(ecospy_module, fmu_dir, tmp_path, monkeypatch):
    """``cable-cosim export-ssp`` loaded by ecos: its connections, and every component's parameter bindings as
    the one parameter set named after the run, which ecos applies at initialization.

    ecos 0.7.2 never removes the folder it unpacks an SSP into (``ecos_ssp_<uuid>`` in the temporary
    directory: its SSP structure is deleted through a base class without a virtual destructor), so the
    temporary directory is pointed into this test's own folder."""
    from master.export.ssp import export_ssp

    (tmp_path / "tmp").mkdir()
    monkeypatch.setenv("TMPDIR", str(tmp_path / "tmp"))

    spec = spec_of("pid_fontsm", 2).replace(overrides={"controller.K_p[1]": 50.0, "plant.F_c[1]": 4.0,
                                                       "reference.amplitude_1[2]": 0.8})
    loop = LoopSpec(spec, fmu_dir)
    ssp = export_ssp(spec, tmp_path / "loop.ssp", fmu_dir)
    theirs = run_ecos(ecospy_module, loop, fmu_dir, connect=True, ssp=ssp)
    assert [p.name[:9] for p in (tmp_path / "tmp").iterdir()] == ["ecos_ssp_"]  # left behind by ecos
    columns, table = ours(spec, fmu_dir)
    assert_bit_for_bit("ecos, FMI 2.0, the exported SSP", max_differences(columns, table, theirs, shift=FEEDTHROUGH))
    # the bindings did reach every component: without them the run is another one
    default_columns, default = ours(spec.replace(overrides={}), fmu_dir)
    j = default_columns.index("plant.q[1]")
    assert np.max(np.abs(theirs["plant.q[1]"] - default[:, j])) > 1e-6
