"""``export-ssp --fmi 3``: the loop with the FMI 3.0 FMUs, run through fmpy's FMI 3.0 API as its SSD says.

fmpy's SSP runner (``fmpy.ssp.simulation.simulate_ssp``, fmpy 0.3.32) makes an ``FMU2Slave`` of every FMU that is
not FMI 1.0 (``instantiate_fmu``) and exchanges through ``getReal``/``setReal``, so it cannot run FMI 3.0 FMUs (it
looks for the FMI 2.0 binary folder ``binaries/linux64``); a test pins that down. The archive is read with fmpy's
SSD reader (which validates it against the SSP 1.0 schema), and a small Jacobi loop written here from the SSD and
the FMI 3.0 standard alone (components, sources, parameter bindings, connections; ``fmpy.fmi3.FMU3Slave``, Event
Mode for the FMUs that declare it) runs its FMI 3.0 FMUs: the signals are those of ``cable-cosim run --coupling
jacobi`` bit for bit, through either FMI version.
"""
from __future__ import annotations

import contextlib
import zipfile
from pathlib import Path

import numpy as np
import pytest

from master.cli.main import main
from master.results.csv_file import read_csv

pytestmark = pytest.mark.fmu
H = 1e-3
T = 1.0
N = int(round(T / H))
MIXED = {"controller.K_p[1]": 50.0, "plant.F_c[1]": 4.0, "reference.amplitude_1[2]": 0.8}  # one per component
SETS = [a for k, v in MIXED.items() for a in ("--set", f"{k}={v!r}")]
OPTIONS = ["--controller", "pid_fontsm", "--scenario", "sine", "--stop-time", repr(T), "--step", repr(H), *SETS]


@pytest.fixture(scope="module")
def ssp3(fmus, tmp_path_factory):
    out = tmp_path_factory.mktemp("ssp3") / "loop.ssp"
    assert main(["export-ssp", "--fmi", "3", *OPTIONS, "--fmu-dir", str(fmus), "--out", str(out)]) == 0
    return out


def ours(fmus: Path, tmp: Path, version: int) -> tuple[list[str], np.ndarray]:
    """``cable-cosim run --coupling jacobi --fmi VERSION``: its CSV's columns and values."""
    out = tmp / f"ours{version}"
    assert main(["run", "--coupling", "jacobi", "--fmi", str(version), *OPTIONS, "--fmu-dir", str(fmus), "--out",
                 str(out), "--name", "ours", "--no-plot", "--progress", "off"]) == 0
    df = read_csv(out / "ours.csv")
    return list(df.columns), df.to_numpy()


def run_ssd_fmi3(ssp: Path, work: Path, stop_time: float, h: float) -> dict[str, np.ndarray]:
    """The SSD's FMI 3.0 FMUs in a Jacobi loop through fmpy's FMU3Slave: {component.output: values at t_k}.

    Written from the SSD and the FMI 3.0 standard alone: every FMU gets its parameter bindings in
    Initialization Mode; one that declares ``hasEventMode`` is instantiated with ``eventModeUsed`` and
    leaves Initialization Mode into Event Mode, the others into Step Mode. The initial exchange: every
    output is read, then every input set, and the outputs of the FMUs in Event Mode (where a get may follow a
    set) read again until nothing changes; an FMU in Step Mode is never read after a set before its step (its
    outputs may depend on no input there). Then at each t_k: an FMU in Event Mode takes its discrete update
    (fmi3UpdateDiscreteStates) and enters Step Mode; every FMU steps to t_k + h, and enters Event Mode if the
    step says an event is due; every output is read, then every input set.
    """
    from fmpy import extract, read_model_description
    from fmpy.fmi3 import FMU3Slave
    from fmpy.ssp.ssd import read_ssd

    ssd = read_ssd(str(ssp))  # validated against the SSP 1.0 schema
    unzipped = Path(extract(str(ssp), unzipdir=str(work / "ssp")))
    fmus: dict[str, FMU3Slave] = {}
    event_mode: dict[str, bool] = {}  # component -> in Event Mode now
    refs: dict[str, dict[str, tuple[str, int]]] = {}  # component -> variable -> (type, value reference)
    try:
        for component in ssd.system.elements:
            path = unzipped / component.source
            md = read_model_description(str(path))
            assert md.fmiVersion == "3.0"
            refs[component.name] = {v.name: (v.type, v.valueReference) for v in md.modelVariables}
            fmu = FMU3Slave(guid=md.guid, unzipDirectory=extract(str(path), unzipdir=str(work / component.name)),
                            modelIdentifier=md.coSimulation.modelIdentifier, instanceName=component.name)
            fmu.instantiate(eventModeUsed=bool(md.coSimulation.hasEventMode))
            fmus[component.name] = fmu
            fmu.enterInitializationMode(startTime=0.0, stopTime=stop_time)
            for binding in component.parameterBindings:
                for parameter in binding.parameterValues[0].parameters:
                    kind, vr = refs[component.name][parameter.name]
                    if kind == "Int32":
                        fmu.setInt32([vr], [int(parameter.value)])
                    else:
                        fmu.setFloat64([vr], [float(parameter.value)])
            fmu.exitInitializationMode()
            event_mode[component.name] = bool(md.coSimulation.hasEventMode)
        links = [(c.startElement, c.startConnector, c.endElement, c.endConnector) for c in ssd.system.connections]
        outputs = [(component.name, connector.name) for component in ssd.system.elements
                   for connector in component.connectors if connector.kind == "output"]
        value: dict[tuple[str, str], float] = {}

        def read(components: set[str]) -> bool:
            changed = False
            for c, v in outputs:
                if c in components:
                    (x,) = fmus[c].getFloat64([refs[c][v][1]])
                    changed |= value.get((c, v)) != x
                    value[(c, v)] = x
            return changed

        def set_inputs() -> None:
            for a, ac, b, bc in links:
                fmus[b].setFloat64([refs[b][bc][1]], [value[(a, ac)]])

        n = int(round(stop_time / h))
        rows = np.full((n + 1, len(outputs)), np.nan)
        read(set(fmus))
        for _ in range(len(links)):  # the initial exchange, until nothing changes
            set_inputs()
            if not read({c for c, e in event_mode.items() if e}):
                break
        else:
            raise AssertionError("the initial exchange did not settle")
        rows[0] = [value[o] for o in outputs]
        for k in range(n):
            for c, fmu in fmus.items():
                if event_mode[c]:
                    while fmu.updateDiscreteStates()[0]:  # discreteStatesNeedUpdate
                        pass
                    fmu.enterStepMode()
                    event_mode[c] = False
                event_due, terminate, _, _ = fmu.doStep(currentCommunicationPoint=k * h, communicationStepSize=h)
                assert not terminate, c
                if event_due:
                    fmu.enterEventMode()
                    event_mode[c] = True
            read(set(fmus))
            rows[k + 1] = [value[o] for o in outputs]
            set_inputs()
    finally:
        for fmu in fmus.values():
            with contextlib.suppress(Exception):  # an instance after an error: its error is the one raised
                fmu.terminate()
            fmu.freeInstance()
    return {f"{c}.{v}": rows[:, j] for j, (c, v) in enumerate(outputs)}


def test_export_ssp_fmi_3_carries_the_fmi3_fmus_as_valid_ssp_1_0(ssp3, fmus):
    from fmpy.ssp.ssd import read_ssd

    ssd = read_ssd(str(ssp3))  # validates against the SSP 1.0 schema
    with zipfile.ZipFile(ssp3) as z:
        for component in ssd.system.elements:
            blob = z.read(component.source)
            assert blob == (fmus / "fmi3" / Path(component.source).name).read_bytes()
        text = z.read("SystemStructure.ssd").decode()
    assert 'fmiVersion="3.0"' in text and "<ssc:Float64" not in text and "<ssc:Real" in text
    kinds = {p.type for c in ssd.system.elements for b in c.parameterBindings for p in b.parameterValues[0].parameters}
    assert kinds == {"Real", "Integer"}  # Float64 and Int32 as SSP 1.0 types


def test_the_ssds_fmi3_fmus_in_fmpys_fmi3_api_give_our_jacobi_run_bit_for_bit(ssp3, fmus, tmp_path):
    columns, three = ours(fmus, tmp_path, 3)
    _, two = ours(fmus, tmp_path, 2)
    assert np.array_equal(two, three)  # the master's FMI 2.0 and FMI 3.0 Jacobi runs
    theirs = run_ssd_fmi3(ssp3, tmp_path, T, H)
    assert set(theirs) >= set(columns) - {"time"}
    diffs = {c: float(np.max(np.abs(theirs[c] - three[:, j]))) for j, c in enumerate(columns) if c != "time"}
    worst = max(diffs, key=diffs.get)
    print(f"\nthe SSD's FMI 3.0 FMUs through fmpy.fmi3: max |difference| over {len(diffs)} signals = "
          f"{diffs[worst]:.3e} ({worst})")
    assert diffs[worst] == 0.0, sorted(diffs.items(), key=lambda kv: -kv[1])[:5]
    assert np.ptp(theirs["controller.tau[1]"]) > 1.0 and three.shape == (N + 1, len(columns))


def test_fmpys_ssp_runner_cannot_load_an_fmi3_fmu(ssp3):
    """fmpy.ssp.simulation.instantiate_fmu makes an FMU2Slave of any FMU that is not FMI 1.0: the FMI 3.0
    binary (binaries/x86_64-linux) is not where FMI 2.0's is. Should fmpy learn FMI 3.0 here, this test fails,
    and its runner can join the comparison above."""
    from fmpy.ssp.simulation import simulate_ssp

    with pytest.raises(Exception, match=r"Cannot find shared library .*binaries/linux64/"):
        simulate_ssp(str(ssp3), start_time=0.0, stop_time=10 * H, step_size=H)
