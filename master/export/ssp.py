"""The loop as an SSP 1.0 archive (:func:`export_ssp`).

``SystemStructure.ssd`` holds the four components (:mod:`master.export.loop`), every connection,
typed connectors with units, every parameter value as a parameter binding (each component's one
parameter set, all of them named after the run, ``sine_pid_fontsm``: an engine that applies the sets
of one name, as ecos does, applies them all), the default experiment
and the step (``osp:FixedStepAlgorithm``, OMSimulator's ``oms:FixedStepMaster`` system annotation and
an ``org.cable_cosim`` annotation); the FMUs are under ``resources/``. Engines that step it in Jacobi
order give ``cable-cosim run --coupling jacobi``. The FMUs are those of the run's FMI version
(``RunSpec.fmi_version``); an FMI 3.0 variable's connector and parameter carry its SSP 1.0 type
(``Float64`` as ``Real``, ``Int32`` as ``Integer``: :data:`master.export.loop.SSP_TYPES`).
"""
from __future__ import annotations

import os
import xml.etree.ElementTree as ET
import zipfile
from collections.abc import Callable
from decimal import Decimal
from pathlib import Path
from typing import Any

from ..config import RunSpec
from .loop import COMPONENTS, SSP_TYPES, LoopSpec, connections, start_value_text

SSD_NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
    "oms": "https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd",
    "cc": "urn:cable_cosim:ssp_annotations",
}
SYSTEM_NAME = "cable_cosim_loop"



def _variables(fmu_path: Path) -> tuple[Any, dict[str, Any]]:
    from fmpy import read_model_description

    md = read_model_description(str(fmu_path), validate=False)
    return md, {v.name: v for v in md.modelVariables}


def _unit_of(v: Any) -> str | None:
    return v.unit or (v.declaredType.unit if v.declaredType is not None else None)


def _decimal(value: float) -> str:
    """A float as xs:decimal text (no exponent), exact to repr: 1e-05 -> 0.00001."""
    return format(Decimal(repr(float(value))), "f")


def write_ssd(spec: LoopSpec, fmu_paths: dict[str, Path]) -> bytes:
    """SystemStructure.ssd (SSP 1.0) of the loop."""
    for prefix, uri in SSD_NS.items():
        ET.register_namespace(prefix, uri)
    q = {p: (lambda tag, _u=u: f"{{{_u}}}{tag}") for p, u in SSD_NS.items()}
    ssd, ssc, ssv, osp, oms, cc = q["ssd"], q["ssc"], q["ssv"], q["osp"], q["oms"], q["cc"]
    cfg = spec.spec
    root = ET.Element(ssd("SystemStructureDescription"), {
        "version": "1.0", "name": f"cable_cosim_{spec.stem}",
        "description": f"cable-cosim closed loop: {cfg.controller} controller, {cfg.scenario} reference, "
                       f"h = {cfg.step:g} s, L = {cfg.tde_delay_steps} step(s)",
        "generationTool": "cable-cosim export-ssp"})
    system = ET.SubElement(root, ssd("System"), {"name": SYSTEM_NAME})
    elements = ET.SubElement(system, ssd("Elements"))
    units: dict[str, Any] = {}
    for comp in COMPONENTS:
        md, variables = _variables(fmu_paths[comp])
        for u in md.unitDefinitions:
            units.setdefault(u.name, u)
        el = ET.SubElement(elements, ssd("Component"), {
            "name": comp, "source": f"resources/{fmu_paths[comp].name}", "type": "application/x-fmu-sharedlibrary",
            "description": md.description or comp})
        conns = ET.SubElement(el, ssd("Connectors"))
        for v in md.modelVariables:
            if v.causality not in ("input", "output"):
                continue
            c = ET.SubElement(conns, ssd("Connector"), {"name": v.name, "kind": v.causality})
            unit, kind = _unit_of(v), SSP_TYPES[v.type]
            ET.SubElement(c, ssc(kind), {"unit": unit} if kind == "Real" and unit else {})
        bindings = ET.SubElement(el, ssd("ParameterBindings"))
        binding = ET.SubElement(bindings, ssd("ParameterBinding"))
        pv = ET.SubElement(binding, ssd("ParameterValues"))
        pset = ET.SubElement(pv, ssv("ParameterSet"), {"version": "1.0", "name": spec.stem})
        params = ET.SubElement(pset, ssv("Parameters"))
        for name, value in spec.parameters[comp].items():
            v = variables[name]
            p = ET.SubElement(params, ssv("Parameter"), {"name": name})
            attrs = {"value": start_value_text(value, v.type)}
            unit, kind = _unit_of(v), SSP_TYPES[v.type]
            if kind == "Real" and unit:
                attrs["unit"] = unit
            ET.SubElement(p, ssv(kind), attrs)
    conns = ET.SubElement(system, ssd("Connections"))
    for a, ac, b, bc in connections():
        ET.SubElement(conns, ssd("Connection"), {"startElement": a, "startConnector": ac, "endElement": b,
                                                 "endConnector": bc})
    # OMSimulator's weakly coupled fixed-step master (schema/oms.xsd of its repository)
    ann = ET.SubElement(ET.SubElement(system, ssd("Annotations")), ssc("Annotation"), {"type": "org.openmodelica"})
    info = ET.SubElement(ET.SubElement(ann, oms("Annotations")), oms("SimulationInformation"))
    ET.SubElement(info, oms("FixedStepMaster"), {"description": "oms-ma", "stepSize": _decimal(cfg.step),
                                                 "relativeTolerance": "0.0001"})
    udefs = ET.SubElement(root, ssd("Units"))
    for name in sorted(units):
        u = units[name]
        ue = ET.SubElement(udefs, ssc("Unit"), {"name": name})
        bu = {k: str(getattr(u.baseUnit, k)) for k in ("kg", "m", "s", "A", "K", "mol", "cd", "rad")
              if u.baseUnit is not None and getattr(u.baseUnit, k)}
        ET.SubElement(ue, ssc("BaseUnit"), bu)
    exp = ET.SubElement(root, ssd("DefaultExperiment"), {"startTime": "0.0", "stopTime": repr(float(cfg.stop_time))})
    anns = ET.SubElement(exp, ssd("Annotations"))
    ann = ET.SubElement(anns, ssc("Annotation"), {"type": "com.opensimulationplatform"})
    alg = ET.SubElement(ann, osp("Algorithm"))
    ET.SubElement(alg, osp("FixedStepAlgorithm"), {"baseStepSize": repr(cfg.step)})
    ann = ET.SubElement(anns, ssc("Annotation"), {"type": "org.cable_cosim"})
    ET.SubElement(ann, cc("Experiment"), {
        "stepSize": repr(cfg.step), "coupling": "jacobi", "controller": cfg.controller, "scenario": cfg.scenario,
        "tdeDelaySteps": str(cfg.tde_delay_steps), "fmiVersion": f"{cfg.fmi_version}.0",
        "description": "fixed step; every FMU steps on the outputs of the previous exchange, as "
                       "'cable-cosim run --coupling jacobi' with the same options"})
    ET.indent(root)
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True)


def export_ssp(run: RunSpec, out: Path | str, fmu_dir: Path | str = "fmus",
               log: Callable[[str], None] | None = None) -> Path:
    """Write the SSP archive of ``run``'s loop to ``out`` (its FMUs of ``run.fmi_version`` from ``fmu_dir``, FMI
    3.0: from its subfolder ``fmi3``); returns its path."""
    spec = LoopSpec(run, Path(fmu_dir))
    fmu_paths = spec.build(log)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp{os.getpid()}")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("SystemStructure.ssd", write_ssd(spec, fmu_paths))
        for comp in COMPONENTS:
            name = f"resources/{fmu_paths[comp].name}"
            if name not in z.namelist():
                z.write(fmu_paths[comp], name)
    os.replace(tmp, out)
    return out


def ssp_parameters(ssp: Path | str) -> dict[str, str]:
    """The parameter bindings of one of our archives as {"component.variable": value text}.

    fmpy's ``simulate_ssp`` does not apply an SSD's parameter bindings itself; pass these
    (as an ``fmpy.ssp.ssd.ParameterSet``) to its ``parameter_set`` argument.
    """
    with zipfile.ZipFile(ssp) as z:
        root = ET.fromstring(z.read("SystemStructure.ssd"))
    out = {}
    for comp in root.iterfind("ssd:System/ssd:Elements/ssd:Component", SSD_NS):
        for p in comp.iterfind("ssd:ParameterBindings/ssd:ParameterBinding/ssd:ParameterValues/"
                               "ssv:ParameterSet/ssv:Parameters/ssv:Parameter", SSD_NS):
            out[f"{comp.get('name')}.{p.get('name')}"] = p[0].attrib["value"]
    return out
