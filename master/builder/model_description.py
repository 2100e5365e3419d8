"""Complete the modelDescription.xml that PythonFMU 0.7.0 (FMI 2.0) or PythonFMU3 0.3.4 (FMI 3.0) writes.

PythonFMU's modelDescription fails ``fmpy validate`` and misleads importers: no
ModelStructure/InitialUnknowns, no output dependencies (OMSimulator then reports a false
algebraic loop) and no units. :func:`complete` adds:

- ``UnitDefinitions`` with SI base-unit exponents (:func:`base_unit`), and a ``unit`` on every Real;
- ``ModelStructure/Outputs`` with the true direct dependencies: the plant's outputs depend on no
  input (they are functions of the state), each controller output on its own joint's inputs;
- ``ModelStructure/InitialUnknowns`` for every output (initial="calculated");
- start values written with ``repr`` (they round-trip to the float64 defaults);
- ``DefaultExperiment`` (0 to 20 s, step 1 ms: ``cable-cosim run``'s defaults) and
  ``canGetAndSetFMUstate``/``canSerializeFMUstate``.

Units and dependencies are those the wrapper's helper object records (``slave.block.units``,
``slave.block.dependencies``, see :mod:`fmu_support`).

:func:`complete3` does the same for FMI 3.0, in its form: ``ModelStructure`` lists
``Output`` and ``InitialUnknown`` elements whose ``dependencies`` are value references, the
capability flags are ``canGetAndSetFMUState``, ``canSerializeFMUState`` and ``hasEventMode``
(true for the sampled-data blocks, whose samples are time events), and ``time`` is the
independent variable. Both forms declare the same variables with the same names, units,
descriptions and start values.
"""
from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from pythonfmu import Fmi2Slave

#: every modelDescription's DefaultExperiment: cable-cosim run's defaults
DEFAULT_EXPERIMENT = {"startTime": "0.0", "stopTime": "20.0", "stepSize": "0.001"}
_BASE = {  # symbol -> SI base-unit exponents (FMI 2.0 BaseUnit attributes)
    "kg": {"kg": 1}, "m": {"m": 1}, "s": {"s": 1}, "rad": {"rad": 1}, "A": {"A": 1}, "K": {"K": 1},
    "N": {"kg": 1, "m": 1, "s": -2},
}


def base_unit(unit: str) -> dict[str, int]:
    """Exponents of a unit written as 'N.m.s/rad', 'rad/s2', 'kg.m2', '1', '1/s', 'N.m/(rad.s)'."""
    exps: dict[str, int] = {}
    parts = unit.split("/")
    for n, part in enumerate(parts):
        sign = 1 if n == 0 else -1
        if n > 0 and part.startswith("(") and part.endswith(")"):
            part = part[1:-1]
        for token in part.split("."):
            if token == "1":
                continue
            m = re.fullmatch(r"([A-Za-z]+)(-?\d*)", token)
            if not m or m.group(1) not in _BASE:
                raise ValueError(f"unit {unit!r}: cannot interpret {token!r}")
            power = int(m.group(2) or 1) * sign
            for b, e in _BASE[m.group(1)].items():
                exps[b] = exps.get(b, 0) + e * power
    return {b: e for b, e in exps.items() if e}


def _default_experiment(root: ET.Element) -> None:
    """DEFAULT_EXPERIMENT as the element before ModelVariables."""
    for old in root.findall("DefaultExperiment"):
        root.remove(old)
    names = [c.tag for c in root]
    root.insert(names.index("ModelVariables"), ET.Element("DefaultExperiment", DEFAULT_EXPERIMENT))


def _unit_definitions(root: ET.Element, units: set[str]) -> None:
    """UnitDefinitions with ``units``, right after CoSimulation (replacing any)."""
    for old in root.findall("UnitDefinitions"):
        root.remove(old)
    ud = ET.Element("UnitDefinitions")
    for u in sorted(units):
        ue = ET.SubElement(ud, "Unit", name=u)
        ET.SubElement(ue, "BaseUnit", {k: str(v) for k, v in base_unit(u).items()})
    pos = [i for i, c in enumerate(root) if c.tag == "CoSimulation"][0] + 1
    root.insert(pos, ud)


def _dependencies(refs: list[str]) -> dict[str, str]:
    """The ``dependencies`` (and ``dependenciesKind``) attributes of a ModelStructure element."""
    attrs = {"dependencies": " ".join(refs)}
    if refs:
        attrs["dependenciesKind"] = " ".join("dependent" for _ in refs)
    return attrs


def complete(xml_bytes: bytes, slave: Fmi2Slave) -> bytes:
    """PythonFMU's modelDescription.xml of ``slave``'s FMU, completed as the module docstring says."""
    block = slave.block
    root = ET.fromstring(xml_bytes)
    svs = root.findall("ModelVariables/ScalarVariable")
    index = {sv.attrib["name"]: i + 1 for i, sv in enumerate(svs)}
    # capabilities and the default experiment
    cs = root.find("CoSimulation")
    assert cs is not None
    cs.set("canGetAndSetFMUstate", "true")
    cs.set("canSerializeFMUstate", "true")
    _default_experiment(root)
    _unit_definitions(root, set(block.units.values()))
    for sv in svs:
        real = sv.find("Real")
        name = sv.attrib["name"]
        if real is not None and name in block.units:
            real.set("unit", block.units[name])
        if real is not None and "start" in real.attrib:
            real.set("start", repr(float(slave.get_real([int(sv.attrib["valueReference"])])[0])))
        if sv.get("causality") == "output":
            sv.set("initial", "calculated")
    # model structure
    for old in root.findall("ModelStructure"):
        root.remove(old)
    ms = ET.SubElement(root, "ModelStructure")
    outs = ET.SubElement(ms, "Outputs")
    init = ET.SubElement(ms, "InitialUnknowns")
    params = [index[sv.attrib["name"]] for sv in svs if sv.get("causality") == "parameter"]
    for sv in svs:
        if sv.get("causality") != "output":
            continue
        name = sv.attrib["name"]
        deps = sorted(index[d] for d in block.dependencies[name])
        ET.SubElement(outs, "Unknown", {"index": str(index[name]), **_dependencies([str(d) for d in deps])})
        ideps = sorted(set(deps) | set(params))
        ET.SubElement(init, "Unknown", {"index": str(index[name]), "dependencies": " ".join(map(str, ideps)),
                                        "dependenciesKind": " ".join("dependent" for _ in ideps)})
    ET.indent(root)
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True)


#: the variable elements of FMI 3.0 that the project's FMI library exchanges
FMI3_TYPES = ("Float64", "Int32", "Boolean", "String")


def complete3(xml_bytes: bytes, slave: Any) -> bytes:
    """PythonFMU3's modelDescription.xml of ``slave``'s FMU, completed as the module docstring says (FMI 3.0)."""
    block = slave.block
    root = ET.fromstring(xml_bytes)
    mv = root.find("ModelVariables")
    cs = root.find("CoSimulation")
    assert mv is not None and cs is not None
    variables = list(mv)
    for v in variables:
        if v.tag not in FMI3_TYPES or v.find("Dimension") is not None:
            raise ValueError(f"{v.get('name')}: a {v.tag}{' array' if v.find('Dimension') is not None else ''}; the "
                             f"FMI library exchanges scalar {', '.join(FMI3_TYPES)} variables only")
    vr = {v.attrib["name"]: v.attrib["valueReference"] for v in variables}
    cs.set("canGetAndSetFMUState", "true")
    cs.set("canSerializeFMUState", "true")
    cs.set("hasEventMode", "true" if block.HAS_EVENTS else "false")
    _default_experiment(root)
    _unit_definitions(root, set(block.units.values()))
    for v in variables:
        name = v.attrib["name"]
        if v.tag == "Float64" and name in block.units:
            v.set("unit", block.units[name])
        if "start" in v.attrib:
            get = slave.get_float64 if v.tag == "Float64" else slave.get_int32
            value = get([int(v.attrib["valueReference"])])[0]
            v.set("start", repr(float(value)) if v.tag == "Float64" else str(int(value)))
        if v.get("causality") == "output":
            v.set("initial", "calculated")
    for old in root.findall("ModelStructure"):
        root.remove(old)
    ms = ET.SubElement(root, "ModelStructure")
    params = [v.attrib["valueReference"] for v in variables if v.get("causality") == "parameter"]
    outputs = [v for v in variables if v.get("causality") == "output"]
    for v in outputs:
        deps = sorted((vr[d] for d in block.dependencies[v.attrib["name"]]), key=int)
        ET.SubElement(ms, "Output", {"valueReference": v.attrib["valueReference"], **_dependencies(deps)})
    for v in outputs:
        deps = sorted(set(vr[d] for d in block.dependencies[v.attrib["name"]]) | set(params), key=int)
        ET.SubElement(ms, "InitialUnknown", {"valueReference": v.attrib["valueReference"], **_dependencies(deps)})
    ET.indent(root)
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True)
