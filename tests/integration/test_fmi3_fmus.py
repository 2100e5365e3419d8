"""The FMI 3.0 FMUs: built with PythonFMU3 over the same blocks as the FMI 2.0 ones, and equal to them.

- every FMI 3.0 FMU passes ``fmpy validate``, carries the project's FMI library as its
  ``binaries/x86_64-linux/<id>.so`` with the resource file it reads (instantiation token and
  capabilities) and no sources of another binary;
- it declares the FMI 2.0 FMU's variables (names, causality, variability, description, unit,
  start values bit for bit), the same output dependencies, DefaultExperiment and capabilities,
  plus ``time`` as the independent variable and ``hasEventMode`` for the sampled-data FMUs;
- driven through fmpy's FMI 3.0 API, each FMU gives the FMI 2.0 FMU's outputs bit for bit:
  the sampled-data ones in Event Mode (set, get, fmi3UpdateDiscreteStates, fmi3DoStep) and in
  Step Mode (set, fmi3DoStep, get), the plant and the reference in Step Mode;
- an FMI 3.0 FMU runs without PythonFMU (FMI 2.0) importable, and ``cable-cosim build --fmi``
  puts each version into its folder.
"""
from __future__ import annotations

import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu

from master.builder import native
from master.builder.layout import fmu_folder, fmu_specs
from tests.integration.fmi3_driver import OK, Raw3
from tests.integration.fmu_driver import Fmu

pytestmark = pytest.mark.fmu
ROOT = Path(__file__).resolve().parents[2]
NAMES = ("CablePlant", "PidFontsm", "PidNftsm", "Pid", "TdeSmc", "Reference", "TdeDelay")
SAMPLED = ("PidFontsm", "PidNftsm", "Pid", "TdeSmc", "TdeDelay")


def test_the_fmi3_specs_are_the_fmi2_ones_with_their_fmi3_wrappers():
    two, three = fmu_specs(2), fmu_specs(3)
    assert list(two) == list(three) == list(NAMES)
    for name in NAMES:
        assert three[name].fmi_version == 3 and three[name].script.name == two[name].script.stem + "3.py"
        assert three[name].script.parent == two[name].script.parent and three[name].variable_step == \
            two[name].variable_step
    assert fmu_folder("fmus", 2) == Path("fmus") and fmu_folder("fmus", 3) == Path("fmus/fmi3")


@pytest.mark.parametrize("name", NAMES)
def test_every_fmi3_fmu_passes_fmpy_validate_and_carries_the_library(fmu3_dir, name):
    path = fmu3_dir / f"{name}.fmu"
    assert validate_fmu(str(path)) == []
    library = native.export_library()
    with zipfile.ZipFile(path) as z:
        names = z.namelist()
        assert z.read(native.linux_member(name, 3)) == library.read_bytes()
        resource = dict(line.split("=", 1) for line in z.read(native.RESOURCE).decode().splitlines()
                        if line and not line.startswith("#"))
    md = read_model_description(str(path))
    assert md.fmiVersion == "3.0" and not any(n.startswith("sources/") for n in names)
    assert resource == {"instantiationToken": md.guid, "modelIdentifier": name, "canGetAndSetFMUState": "true",
                        "canSerializeFMUState": "true", "hasEventMode": "true" if name in SAMPLED else "false"}


def _variables(md):
    kinds = {"Real": "float", "Float64": "float", "Integer": "int", "Int32": "int"}
    out = {}
    for v in md.modelVariables:
        start = None if v.start is None else (float(v.start) if kinds[v.type] == "float" else int(v.start))
        out[v.name] = (kinds[v.type], v.causality, v.variability, v.description, v.unit, start, v.initial)
    return out


@pytest.mark.parametrize("name", NAMES)
def test_an_fmi3_fmu_declares_the_fmi2_fmus_variables_dependencies_and_experiment(fmu_dir, fmu3_dir, name):
    md2 = read_model_description(str(fmu_dir / f"{name}.fmu"))
    md3 = read_model_description(str(fmu3_dir / f"{name}.fmu"))
    v2, v3 = _variables(md2), _variables(md3)
    assert v3.pop("time") == ("float", "independent", "continuous", "simulation time", "s", None, None)
    assert v3 == v2  # names in the same order, every attribute, start values bit for bit
    assert list(v3) == list(v2)
    assert md3.variableNamingConvention == md2.variableNamingConvention == "structured"

    def deps(md):
        return {u.variable.name: sorted(d.name for d in u.dependencies or []) for u in md.outputs}

    assert deps(md3) == deps(md2) and deps(md3)
    assert {u.variable.name for u in md3.initialUnknowns} == set(deps(md3))
    e2, e3 = md2.defaultExperiment, md3.defaultExperiment
    assert (e3.startTime, e3.stopTime, e3.stepSize) == (e2.startTime, e2.stopTime, e2.stepSize) == ("0.0", "20.0",
                                                                                                     "0.001")
    cs2, cs3 = md2.coSimulation, md3.coSimulation
    assert cs3.canGetAndSetFMUstate and cs3.canSerializeFMUstate and not cs3.needsExecutionTool  # fmpy's names
    assert cs3.canHandleVariableCommunicationStepSize == cs2.canHandleVariableCommunicationStepSize
    assert cs3.hasEventMode == (name in SAMPLED)
    assert (md3.description, md3.author, md3.license) == (md2.description, md2.author, md2.license)
    assert {u.name for u in md3.unitDefinitions} == {u.name for u in md2.unitDefinitions} | {"s"}


def _inputs(n_steps: int, names: list[str], seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.normal(scale=0.3, size=(n_steps, len(names)))


@pytest.mark.parametrize("name", SAMPLED)
def test_a_sampled_fmu_gives_the_fmi2_outputs_in_event_mode_and_in_step_mode(fmu_dir, fmu3_dir, name):
    n, h = 300, 1e-3
    two = Fmu(fmu_dir / f"{name}.fmu", "two")
    two.start(stop_time=1.0)
    get2, put2 = two.port(two.outputs)
    set2 = two.port(two.inputs)[1]
    step2 = two.stepper()
    event, step = Raw3(fmu3_dir / f"{name}.fmu"), Raw3(fmu3_dir / f"{name}.fmu")
    event.start(event_mode=True, stop=1.0)
    step.start(event_mode=False, stop=1.0)
    u = _inputs(n, two.inputs, seed=len(name))
    gauss_seidel, jacobi = [], []
    for k in range(n):
        set2(list(u[k]))
        gauss_seidel.append(get2())
        step2(k * h, h)
        y = event.event_exchange(k * h, h, two.inputs, list(u[k]), two.outputs, enter=k > 0)
        assert y == gauss_seidel[-1], (k, y, gauss_seidel[-1])
        assert step.set(two.inputs, list(u[k])) == OK
        status, flags = step.step(k * h, h)
        assert status == OK and flags == (False, False, False, k * h + h), (k, flags)  # t + h, as the importer adds
        jacobi.append(step.get(two.outputs))
    # in Step Mode the outputs read after the step are the sample just taken: the Gauss-Seidel values, one exchange on
    assert [y for _, y in jacobi] == gauss_seidel and all(s == OK for s, _ in jacobi)
    two.free()


@pytest.mark.parametrize("name", ["CablePlant", "Reference"])
def test_a_continuous_fmu_gives_the_fmi2_outputs_in_step_mode(fmu_dir, fmu3_dir, name):
    n, h = 300, 1e-3
    two = Fmu(fmu_dir / f"{name}.fmu", "two")
    two.start(stop_time=1.0)
    get2 = two.port(two.outputs)[0]
    step2 = two.stepper()
    three = Raw3(fmu3_dir / f"{name}.fmu")
    three.start(event_mode=False, stop=1.0)
    u = _inputs(n, two.inputs, seed=1) * 20.0
    assert three.get(two.outputs) == (OK, get2())
    for k in range(n):
        if two.inputs:
            two.port(two.inputs)[1](list(u[k]))
            assert three.set(two.inputs, list(u[k])) == OK
        step2(k * h, h)
        status, flags = three.step(k * h, h)
        assert status == OK and flags == (False, False, False, k * h + h)
        assert three.get(two.outputs) == (OK, get2()), k
    two.free()
    assert three.instantiate(event_mode=True) is None  # hasEventMode="false": eventModeUsed is refused
    assert "hasEventMode" in three.errors()[-1][2]


NO_PYTHONFMU = r"""
import sys
sys.modules["pythonfmu"] = None  # FMI 2.0's PythonFMU cannot be imported
from tests.integration.fmi3_driver import OK, Raw3
for path in sys.argv[1:]:
    r = Raw3(path)
    r.start(event_mode=r.md.coSimulation.hasEventMode)
    for k in range(10):
        if r.md.coSimulation.hasEventMode:
            r.event_exchange(k * 1e-3, 1e-3, r.inputs, [0.1] * len(r.inputs), r.outputs, enter=k > 0)
        else:
            assert r.step(k * 1e-3, 1e-3)[0] == OK, r.log
    assert r("fmi3Terminate") == OK
    r.free()
assert not any(m.split(".")[0] == "pythonfmu" for m in sys.modules if sys.modules[m] is not None)
print("ran", len(sys.argv) - 1)
"""


def test_the_fmi3_fmus_run_without_pythonfmu(fmu3_dir):
    proc = subprocess.run([sys.executable, "-c", NO_PYTHONFMU, *[str(fmu3_dir / f"{n}.fmu") for n in NAMES]],
                          cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0 and proc.stdout.strip() == f"ran {len(NAMES)}", proc.stderr[-3000:]


def test_cable_cosim_build_fmi_all_puts_each_version_into_its_folder(fmu_dir, fmu3_dir, tmp_path):
    out = tmp_path / "fmus"
    for version, built in ((2, fmu_dir), (3, fmu3_dir)):  # the session's builds are fresh: copies are up to date
        fmu_folder(out, version).mkdir(parents=True)
        for name in NAMES:
            (fmu_folder(out, version) / f"{name}.fmu").write_bytes((built / f"{name}.fmu").read_bytes())
    proc = subprocess.run([sys.executable, "-m", "master.cli", "build", "--fmi", "all", "--out", str(out)],
                          cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.splitlines() == [
        f"7 FMI 2.0 FMUs in {out}: " + ", ".join(f"{n}.fmu" for n in NAMES),
        f"7 FMI 3.0 FMUs in {out / 'fmi3'}: " + ", ".join(f"{n}.fmu" for n in NAMES)]
    assert "building" not in proc.stderr  # both up to date
    for name in NAMES:
        assert read_model_description(str(out / f"{name}.fmu")).fmiVersion == "2.0"
        assert read_model_description(str(out / "fmi3" / f"{name}.fmu")).fmiVersion == "3.0"
