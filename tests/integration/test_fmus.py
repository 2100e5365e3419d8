"""The built FMUs: validity, units, model structure, stamps, and their own error handling."""
from __future__ import annotations

import shutil
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.validation import validate_fmu

from master.builder.layout import fmu_specs
from master.builder.stamp import fmu_stamp, is_stale, source_hash
from master.fmi import FmuError, FmuInstance

pytestmark = pytest.mark.fmu
ROOT = Path(__file__).resolve().parents[2]


def model_description(path):
    with zipfile.ZipFile(path) as z:
        return ET.fromstring(z.read("modelDescription.xml"))


@pytest.mark.parametrize("name", sorted(fmu_specs()))
def test_fmpy_validate_finds_no_problem(fmu_dir, name):
    assert validate_fmu(str(fmu_dir / f"{name}.fmu")) == []


@pytest.mark.parametrize("name", sorted(fmu_specs()))
def test_every_real_has_a_defined_unit_and_a_description(fmu_dir, name):
    root = model_description(fmu_dir / f"{name}.fmu")
    defined = {u.get("name") for u in root.find("UnitDefinitions")}
    for sv in root.find("ModelVariables"):
        assert sv.get("description"), sv.get("name")
        real = sv.find("Real")
        if real is not None:
            assert real.get("unit") in defined, sv.get("name")
    assert root.find("CoSimulation").get("needsExecutionTool") == "false"


def _structure(root):
    svs = list(root.find("ModelVariables"))
    names = {str(i + 1): sv.get("name") for i, sv in enumerate(svs)}
    outs = {}
    for u in root.find("ModelStructure/Outputs"):
        deps = u.get("dependencies")
        outs[names[u.get("index")]] = sorted(names[d] for d in deps.split()) if deps else []
    init = {names[u.get("index")] for u in root.find("ModelStructure/InitialUnknowns")}
    return outs, init


def test_plant_outputs_have_no_direct_feedthrough(fmu_dir):
    outs, init = _structure(model_description(fmu_dir / "CablePlant.fmu"))
    assert set(outs) == {f"{b}[{i}]" for b in ("q", "dq", "ddq", "theta", "dtheta", "tau_j") for i in (1, 2)}
    assert all(deps == [] for deps in outs.values())
    assert init == set(outs)


def test_controller_torque_depends_on_its_own_joint_inputs(fmu_dir):
    outs, init = _structure(model_description(fmu_dir / "PidFontsm.fmu"))
    expected = sorted(f"{b}[1]" for b in ("qd", "dqd", "ddqd", "q", "dq", "tau_delayed", "ddq_delayed"))
    assert outs["tau[1]"] == expected
    assert all(name.endswith("[2]") for name in outs["tau[2]"])
    assert init == set(outs)


def test_fmu_scripts_have_distinct_module_names(fmu_dir):
    mods = []
    for name in fmu_specs():
        with zipfile.ZipFile(fmu_dir / f"{name}.fmu") as z:
            mods.append(z.read("resources/slavemodule.txt").decode().strip())
    assert len(set(mods)) == len(mods)


def test_build_stamp_detects_stale_fmus(fmu_dir, tmp_path):
    path = fmu_dir / "CablePlant.fmu"
    digest = source_hash(fmu_specs()["CablePlant"])
    assert fmu_stamp(path)["source_hash"] == digest
    assert digest != source_hash(fmu_specs()["Reference"])  # each FMU's stamp hashes what it carries
    assert not is_stale(path, digest)
    assert is_stale(path, digest="0" * 64)
    assert is_stale(tmp_path / "missing.fmu", digest)


def test_plant_fmu_rejects_bad_parameters_itself(fmu_dir):
    """Used without our master, the FMU still validates its parameters and reports why."""
    inst = FmuInstance(fmu_dir / "CablePlant.fmu", "plant")
    try:
        with pytest.raises(FmuError, match=r"m2 = -1.0 is not allowed"):
            inst.initialize(0.0, 1.0, {"m2": -1.0})
        assert any("logStatusError" in m for m in inst.messages)
    finally:
        inst.close()


def test_controller_fmu_rejects_a_step_that_is_not_its_sample_period(fmu_dir):
    inst = FmuInstance(fmu_dir / "PidFontsm.fmu", "controller")
    try:
        inst.initialize(0.0, 1.0, {})
        with pytest.raises(FmuError, match=r"communication step 0.0015 s differs from the controller's sample_period"):
            inst.do_step(0.0, 0.0015)
    finally:
        inst.close()


def test_info_lists_variables_with_units(fmu_dir, capsys):
    from master.cli.main import main
    assert main(["info", str(fmu_dir / "PidFontsm.fmu")]) == 0
    out = capsys.readouterr().out
    assert "K_p[1]" in out and "tau[2]" in out and "N.m" in out and "60" in out


def test_controller_fmu_rejects_non_finite_inputs(fmu_dir):
    inst = FmuInstance(fmu_dir / "PidFontsm.fmu", "controller")
    try:
        inst.initialize(0.0, 1.0, {})
        port = inst.real_port(["q[2]"])
        port.values[0] = float("nan")
        port.write()
        with pytest.raises(FmuError, match=r"input q\[2\] = nan is not allowed: inputs must be finite"):
            inst.do_step(0.0, 1e-3)
    finally:
        inst.close()


def test_plant_fmu_rejects_a_non_finite_torque(fmu_dir):
    inst = FmuInstance(fmu_dir / "CablePlant.fmu", "plant")
    try:
        inst.initialize(0.0, 1.0, {})
        port = inst.real_port(["tau[1]"])
        port.values[0] = float("inf")
        port.write()
        with pytest.raises(FmuError, match=r"input tau = \(inf, 0.0\) N.m is not allowed: must be finite"):
            inst.do_step(0.0, 1e-3)
    finally:
        inst.close()


def test_mixed_and_partial_blocks_read_and_write_like_single_variables(fmu_dir):
    """The wrappers' precomputed get/set plans: any block of value references gives the per-variable values."""
    inst = FmuInstance(fmu_dir / "PidFontsm.fmu", "controller")
    try:
        inst.initialize(0.0, 1.0, {"K_p[2]": 55.0})
        mixed = inst.real_port(["tau[2]", "K_p[2]", "q[1]", "s1[1]"])
        inputs = inst.real_port(["q[1]", "dqd[2]"])
        inputs.values[:] = [0.25, -0.5]
        inputs.write()
        block = list(mixed.read())
        singles = [float(inst.real_port([n]).read()[0]) for n in ("tau[2]", "K_p[2]", "q[1]", "s1[1]")]
        assert block == singles
        assert block[1] == 55.0 and block[2] == 0.25
        mixed_set = inst.real_port(["q[2]", "K_p[1]"])  # an input and a parameter in one block
        mixed_set.values[:] = [0.125, 61.0]
        with pytest.raises(FmuError, match=r"parameter K_p\[1\] has variability fixed"):
            mixed_set.write()  # fixed parameters only before exitInitializationMode
    finally:
        inst.close()
    inst = FmuInstance(fmu_dir / "PidFontsm.fmu", "controller")
    try:
        inst.call("setupExperiment", inst.fmu.setupExperiment, None, 0.0, 1.0)
        inst.call("enterInitializationMode", inst.fmu.enterInitializationMode)
        mixed_set = inst.real_port(["q[2]", "K_p[1]"])
        mixed_set.values[:] = [0.125, 61.0]
        mixed_set.write()
        assert list(inst.real_port(["q[2]", "K_p[1]"]).read()) == [0.125, 61.0]
    finally:
        inst.close()


@pytest.mark.parametrize("name", sorted(fmu_specs()))
def test_every_fmu_can_be_instantiated_again_and_again_in_one_process(fmu_dir, name):
    """PythonFMU's loader runs the script again at every instantiation (see fmu_support): same outputs each time."""
    path = fmu_dir / f"{name}.fmu"
    md = read_model_description(str(path))
    inputs = [v.valueReference for v in md.modelVariables if v.causality == "input"]
    outputs = [v.valueReference for v in md.modelVariables if v.causality == "output"]
    h = 1e-3  # the default sample_period of the sampled FMUs
    unzip = extract(str(path))
    runs = []
    try:
        for n in range(3):
            fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier,
                            instanceName=f"{name}{n}")
            fmu.instantiate()
            fmu.setupExperiment(startTime=0.0)
            fmu.enterInitializationMode()
            fmu.exitInitializationMode()
            rows = []
            for k in range(5):
                if inputs:
                    fmu.setReal(inputs, [0.01 * (k + 1) * (j + 1) for j in range(len(inputs))])
                rows.append(fmu.getReal(outputs))
                fmu.doStep(k * h, h)
                rows.append(fmu.getReal(outputs))
            fmu.terminate()
            fmu.freeInstance()
            runs.append(rows)
    finally:
        shutil.rmtree(unzip, ignore_errors=True)
    assert any(any(row) for row in runs[0]), "the outputs never leave 0: the test would prove nothing"
    assert runs[1] == runs[0]
    assert runs[2] == runs[0]
