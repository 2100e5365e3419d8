"""The build: archive verification and rebuild of a corrupt FMU, start values, capabilities."""
from __future__ import annotations

import importlib.util
import math
import shutil
import struct
import sys
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import pytest

from fmu_support.paramspec import flatten
from master.builder.fmus import build_all
from master.builder.layout import fmu_specs
from master.builder.stamp import BUILD_STAMP, verify_fmu
from master.registry import controllers
from plant_fmu.params import PlantParams

pytestmark = pytest.mark.fmu


def model_description(path):
    with zipfile.ZipFile(path) as z:
        return ET.fromstring(z.read("modelDescription.xml"))


def corrupt_in_place(path: Path, member: str) -> None:
    """Overwrite bytes inside one member's stored data; the zip directory stays intact."""
    with zipfile.ZipFile(path) as z:
        info = z.getinfo(member)
    with open(path, "r+b") as f:
        f.seek(info.header_offset)
        header = f.read(30)
        name_len, extra_len = struct.unpack("<HH", header[26:30])
        start = info.header_offset + 30 + name_len + extra_len
        f.seek(start + info.compress_size // 2)
        chunk = f.read(8)
        f.seek(start + info.compress_size // 2)
        f.write(bytes(b ^ 0xFF for b in chunk))


@pytest.fixture
def copy_dir(fmu_dir, tmp_path):
    for name in fmu_specs():
        shutil.copy(fmu_dir / f"{name}.fmu", tmp_path / f"{name}.fmu")
    return tmp_path


@pytest.mark.parametrize("member", ["binaries/linux64/CablePlant.so", "dynamics.py", "modelDescription.xml"])
def test_build_rebuilds_an_fmu_corrupted_inside_an_intact_zip_directory(copy_dir, member):
    path = copy_dir / "CablePlant.fmu"
    with zipfile.ZipFile(path) as z:
        member = next(n for n in z.namelist() if n.endswith(member))
    corrupt_in_place(path, member)
    with zipfile.ZipFile(path) as z:
        assert member in z.namelist()  # the directory still reads
    problem = verify_fmu(path)
    assert problem is not None and member in problem and "\n" not in problem, problem
    logged: list[str] = []
    build_all(copy_dir, log=logged.append)
    assert logged == [f"building 1 FMU into {copy_dir}/ (once, about 3 s)", f"rebuilt {problem}"]
    assert verify_fmu(path) is None


def test_verify_detects_bundled_code_that_differs_from_the_stamp(copy_dir):
    path = copy_dir / "PidFontsm.fmu"
    rewritten = copy_dir / "rewritten.fmu"
    with zipfile.ZipFile(path) as zin, zipfile.ZipFile(rewritten, "w", zipfile.ZIP_DEFLATED) as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename.endswith("/pid_fontsm.py"):
                data += b"\nK_EXTRA = 1\n"
            zout.writestr(item, data)
    shutil.move(rewritten, path)
    assert verify_fmu(path) == f"{path}: the bundled files differ from those recorded in its build stamp"
    build_all(copy_dir, names={"PidFontsm"}, log=None)
    assert verify_fmu(path) is None


def test_verify_names_a_missing_stamp_and_a_file_that_is_not_an_fmu(copy_dir):
    path = copy_dir / "Pid.fmu"
    stripped = copy_dir / "stripped.fmu"
    with zipfile.ZipFile(path) as zin, zipfile.ZipFile(stripped, "w") as zout:
        for item in zin.infolist():
            if item.filename != BUILD_STAMP:
                zout.writestr(item, zin.read(item.filename))
    assert verify_fmu(stripped) == f"{stripped}: no readable build stamp {BUILD_STAMP}"
    junk = copy_dir / "junk.fmu"
    junk.write_bytes(b"not a zip")
    assert "not a readable FMU archive" in verify_fmu(junk)
    assert verify_fmu(copy_dir / "missing.fmu") == f"{copy_dir / 'missing.fmu'}: no such file"
    assert all(verify_fmu(copy_dir / f"{name}.fmu") is None for name in fmu_specs())


def _starts(root) -> dict[str, str]:
    return {sv.get("name"): sv.find("Real").get("start") for sv in root.iterfind("ModelVariables/ScalarVariable")
            if sv.find("Real") is not None and sv.find("Real").get("start") is not None}


@pytest.mark.parametrize("name", sorted(fmu_specs()))
def test_every_python_file_of_an_fmu_carries_its_hash_checked_bytecode(fmu_dir, name):
    """The FMU's modules load without being compiled, also on a host that writes no bytecode: beside each
    source under resources/, the .pyc of the building Python, valid for that source's hash only (PEP 552)."""
    with zipfile.ZipFile(fmu_dir / f"{name}.fmu") as z:
        sources = [n for n in z.namelist() if n.startswith("resources/") and n.endswith(".py")]
        assert any("plant_fmu" in n or "controller_fmu" in n or "signal_fmu" in n for n in sources)
        for source in sources:
            folder, _, file = source.rpartition("/")
            pyc = z.read(f"{folder}/__pycache__/{file[:-3]}.{sys.implementation.cache_tag}.pyc")
            assert pyc[:4] == importlib.util.MAGIC_NUMBER, source
            assert int.from_bytes(pyc[4:8], "little") == 0b11, source  # hash-based and checked
            assert pyc[8:16] == importlib.util.source_hash(z.read(source)), source


def test_start_values_round_trip_to_the_parameter_defaults(fmu_dir):
    schemas = {"CablePlant": PlantParams(), **{e.fmu: e.law.Params() for e in controllers().values()}}
    checked = 0
    for fmu, params in schemas.items():
        starts = _starts(model_description(fmu_dir / f"{fmu}.fmu"))
        for p in flatten(params):
            if not p.is_integer:
                assert float(starts[p.name]) == p.value, (fmu, p.name, starts[p.name], p.value)
                assert starts[p.name] == repr(p.value)
                checked += 1
    assert checked > 50
    plant = _starts(model_description(fmu_dir / "CablePlant.fmu"))
    assert plant["g"] == "9.8" and float(plant["tau_d_frequency"]) == math.pi / 2


@pytest.mark.parametrize("name", sorted(fmu_specs()))
def test_every_start_value_is_the_shortest_repr_of_a_float(fmu_dir, name):
    for text in _starts(model_description(fmu_dir / f"{name}.fmu")).values():
        assert repr(float(text)) == text


@pytest.mark.parametrize("name", sorted(fmu_specs()))
def test_every_fmu_declares_fmu_state_and_the_default_experiment(fmu_dir, name):
    root = model_description(fmu_dir / f"{name}.fmu")
    cs = root.find("CoSimulation")
    assert cs.get("canGetAndSetFMUstate") == "true" and cs.get("canSerializeFMUstate") == "true"
    exp = root.find("DefaultExperiment")
    assert exp.attrib == {"startTime": "0.0", "stopTime": "20.0", "stepSize": "0.001"}


def test_run_rebuilds_a_corrupt_fmu_and_says_so_in_one_line(copy_dir, tmp_path, capsys):
    from master.cli.main import main

    path = copy_dir / "PidFontsm.fmu"
    member = "modelDescription.xml"
    corrupt_in_place(path, member)
    problem = verify_fmu(path)
    assert main(["run", "--stop-time", "0.01", "--fmu-dir", str(copy_dir), "--out", str(tmp_path / "out"),
                 "--no-plot", "--progress", "off"]) == 0
    err = capsys.readouterr().err
    assert f"rebuilt {problem}\n" in err and member in problem
    assert verify_fmu(path) is None
