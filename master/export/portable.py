"""The loop for other FMI tools: an SSP 1.0 archive, a container FMU, and a native host's environment.

- :func:`export_ssp` writes ``SystemStructure.ssd`` with the four components
  (``reference``, ``tde``, ``controller``, ``plant``), every connection, typed connectors
  with units, every parameter value as a parameter binding, the default experiment and
  the step (``osp:FixedStepAlgorithm``, OMSimulator's ``oms:FixedStepMaster`` system
  annotation and an ``org.cable_cosim`` annotation), and the FMUs under ``resources/``.
- :func:`export_container` builds one FMI 2.0 co-simulation FMU of the loop with
  fmu-manipulation-toolbox; the signals of our CSV are its outputs, ``plant_q_1`` for
  ``plant.q[1]``.
- :func:`native_env` is the environment a native FMI host needs to load PythonFMU FMUs.

Both exports step the loop as ``cable-cosim run --coupling jacobi``; ``docs/other_tools.md``
gives each engine's timing. The connections::

    reference.{qd,dqd,ddqd}[i] -> controller.{qd,dqd,ddqd}[i]
    plant.{q,dq}[i]            -> controller.{q,dq}[i]
    plant.dq[i]                -> tde.dq[i]
    controller.tau[i]          -> plant.tau[i], tde.tau[i]
    tde.{tau,ddq}_delayed[i]   -> controller.{tau,ddq}_delayed[i]
"""
from __future__ import annotations

import argparse
import dataclasses
import os
import shlex
import shutil
import sys
import sysconfig
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from decimal import Decimal
from pathlib import Path
from typing import Any

from controller_fmu.base import INPUT_NAMES
from fmu_support.paramspec import flatten
from signal_fmu.reference import REFERENCE_OUTPUTS, SCENARIOS

from ..cli.options import HelpFormatter, add_run_options, config_from_args
from ..cosim import PLANT_OUTPUTS, TDE_OUTPUTS, ConfigError, ResolvedConfig, RunConfig

SSD_NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
    "oms": "https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd",
    "cc": "urn:cable_cosim:ssp_annotations",
}
#: SSP component (instance) names, in the archive's order; they are also our master's CSV prefixes
COMPONENTS = ("reference", "tde", "controller", "plant")
SCENARIO_CODES = {name: i + 1 for i, name in enumerate(SCENARIOS)}  # as signal_fmu/reference_fmu.py
SYSTEM_NAME = "cable_cosim_loop"


def _pairs(base: str) -> list[str]:
    return [f"{base}[1]", f"{base}[2]"]


def connections() -> list[tuple[str, str, str, str]]:
    """Every connection of the loop: (start component, start connector, end component, end connector)."""
    out = []
    for base in ("qd", "dqd", "ddqd"):
        out += [("reference", v, "controller", v) for v in _pairs(base)]
    for base in ("q", "dq"):
        out += [("plant", v, "controller", v) for v in _pairs(base)]
    out += [("plant", v, "tde", v) for v in _pairs("dq")]
    out += [("controller", v, "plant", v) for v in _pairs("tau")]
    out += [("controller", v, "tde", v) for v in _pairs("tau")]
    for base in ("tau_delayed", "ddq_delayed"):
        out += [("tde", v, "controller", v) for v in _pairs(base)]
    assert sorted(c[3] for c in out if c[2] == "controller") == sorted(INPUT_NAMES)  # every input, once
    return out


# ------------------------------------------------------------------ the run
@dataclasses.dataclass
class LoopSpec:
    """What an exported loop contains: the FMU per component and every parameter value."""

    resolved: ResolvedConfig
    fmus: dict[str, str]  # component -> model identifier
    parameters: dict[str, dict[str, float | int]]  # component -> {FMI name: value}

    @property
    def config(self) -> RunConfig:
        return self.resolved.config

    @property
    def stem(self) -> str:
        return f"{self.config.scenario}_{self.config.controller}"


def loop_spec(config: RunConfig) -> LoopSpec:
    """Resolve a run configuration into the FMUs and the complete parameter values of the loop.

    Every parameter is bound (not only those that differ from the FMUs' defaults), so
    the archive reproduces the run even with FMUs whose defaults change.
    """
    resolved = config.validate()
    entry = resolved.entry

    def values(obj) -> dict[str, float | int]:
        return {p.name: p.value for p in flatten(obj)}

    ref = {"scenario": SCENARIO_CODES[config.scenario], **values(resolved.reference)}
    ctrl = {**values(resolved.controller), "sample_period": config.step}
    tde = {"n_L": config.tde_delay_steps, "sample_period": config.step}
    return LoopSpec(resolved, {"reference": "Reference", "tde": "TdeDelay", "controller": entry.fmu,
                             "plant": "CablePlant"},
                    {"reference": ref, "tde": tde, "controller": ctrl, "plant": values(resolved.plant)})


def _build(spec: LoopSpec, log) -> dict[str, Path]:
    from ..build.fmus import build_all

    paths = build_all(spec.config.fmu_dir, names=set(spec.fmus.values()), log=log)
    return {comp: paths[mid] for comp, mid in spec.fmus.items()}


def _variables(fmu_path: Path):
    from fmpy import read_model_description

    md = read_model_description(str(fmu_path), validate=False)
    return md, {v.name: v for v in md.modelVariables}


def _unit_of(v) -> str | None:
    return v.unit or (v.declaredType.unit if v.declaredType is not None else None)


def _fmt(value: float | int, fmi_type: str | None = None) -> str:
    """A parameter value as SSV/start-value text: an integer for Integer variables, repr (round trip) for Reals."""
    integer = fmi_type == "Integer" if fmi_type else isinstance(value, int) and not isinstance(value, bool)
    return str(int(value)) if integer else repr(float(value))


def _decimal(value: float) -> str:
    """A float as xs:decimal text (no exponent), exact to repr: 1e-05 -> 0.00001."""
    return format(Decimal(repr(float(value))), "f")


# ---------------------------------------------------------------- SSP export
def write_ssd(spec: LoopSpec, fmu_paths: dict[str, Path]) -> bytes:
    """SystemStructure.ssd (SSP 1.0) of the loop."""
    for prefix, uri in SSD_NS.items():
        ET.register_namespace(prefix, uri)
    q = {p: (lambda tag, _u=u: f"{{{_u}}}{tag}") for p, u in SSD_NS.items()}
    ssd, ssc, ssv, osp, oms, cc = q["ssd"], q["ssc"], q["ssv"], q["osp"], q["oms"], q["cc"]
    cfg = spec.config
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
            unit = _unit_of(v)
            ET.SubElement(c, ssc(v.type), {"unit": unit} if v.type == "Real" and unit else {})
        bindings = ET.SubElement(el, ssd("ParameterBindings"))
        binding = ET.SubElement(bindings, ssd("ParameterBinding"))
        pv = ET.SubElement(binding, ssd("ParameterValues"))
        pset = ET.SubElement(pv, ssv("ParameterSet"), {"version": "1.0", "name": f"{comp}_{spec.stem}"})
        params = ET.SubElement(pset, ssv("Parameters"))
        for name, value in spec.parameters[comp].items():
            v = variables[name]
            p = ET.SubElement(params, ssv("Parameter"), {"name": name})
            attrs = {"value": _fmt(value, v.type)}
            unit = _unit_of(v)
            if v.type == "Real" and unit:
                attrs["unit"] = unit
            ET.SubElement(p, ssv(v.type), attrs)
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
        "tdeDelaySteps": str(cfg.tde_delay_steps),
        "description": "fixed step; every FMU steps on the outputs of the previous exchange, as "
                       "'cable-cosim run --coupling jacobi' with the same options"})
    ET.indent(root)
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True)


def export_ssp(config: RunConfig, out: Path | str, log=None) -> Path:
    """Write the SSP archive of ``config``'s loop to ``out``; returns its path."""
    spec = loop_spec(config)
    fmu_paths = _build(spec, log)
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


# ---------------------------------------------------------- container export
def port_name(component: str, variable: str) -> str:
    """Portable exposed name of a component's variable: plant, q[1] -> plant_q_1."""
    return f"{component}_{variable.replace('[', '_').replace(']', '')}"


def recorded_signals(spec: LoopSpec) -> list[tuple[str, str]]:
    """(component, variable) of every signal our master records, in its CSV column order."""
    law = spec.resolved.entry.law
    return ([("reference", v) for v in REFERENCE_OUTPUTS] + [("plant", v) for v in PLANT_OUTPUTS]
            + [("tde", v) for v in TDE_OUTPUTS] + [("controller", v) for v in law.output_names()])


def export_container(config: RunConfig, out: Path | str, log=None, mt: bool = False) -> Path:
    """Build a container FMU of ``config``'s loop with fmu-manipulation-toolbox; returns its path.

    The container steps its embedded FMUs in its parallel (Jacobi) mode with the run's
    step; the parameter values are the embedded FMUs' start values.
    """
    spec = loop_spec(config)
    try:
        from fmu_manipulation_toolbox.assembly import AssemblyNode
    except ImportError:  # pragma: no cover - depends on the installation
        raise ConfigError("export-container needs fmu-manipulation-toolbox: pip install fmu-manipulation-toolbox") \
            from None
    import logging

    out = Path(out).resolve()
    if out.suffix != ".fmu":
        raise ConfigError(f"--out {str(out)!r} is not allowed: a container FMU's file name must end in .fmu")
    identifier = out.stem
    if not (identifier.isidentifier() and identifier.isascii()):
        raise ConfigError(f"--out {str(out)!r} is not allowed: the file name (without .fmu) is the container's "
                          f"model identifier and must be letters, digits and underscores, not starting with a digit")
    fmu_paths = _build(spec, log)
    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="cable_cosim_container_") as tmp_name:
        tmp = Path(tmp_name)
        names = {}
        for comp in COMPONENTS:  # one embedded FMU file per component, named after it
            names[comp] = f"{comp}.fmu"
            shutil.copyfile(fmu_paths[comp], tmp / names[comp])
        node = AssemblyNode(f"{identifier}.fmu", step_size=config.step, mt=mt, auto_link=False, auto_input=False,
                            auto_output=False, auto_parameter=False)
        for comp in COMPONENTS:
            node.add_fmu(names[comp])
        for a, ac, b, bc in connections():
            node.add_link(names[a], ac, names[b], bc)
        for comp, var in recorded_signals(spec):
            node.add_output(names[comp], var, port_name(comp, var))
        for comp in COMPONENTS:
            for name, value in spec.parameters[comp].items():
                node.add_start_value(names[comp], name, _fmt(value))
        fmt_logger = logging.getLogger("fmu_manipulation_toolbox")
        level = fmt_logger.level
        if log is None:
            fmt_logger.setLevel(logging.ERROR)
        try:
            node.make_fmu(tmp)
        finally:
            fmt_logger.setLevel(level)
        built = tmp / f"{identifier}.fmu"
        tmp_dest = out.with_name(f".{out.name}.tmp{os.getpid()}")
        shutil.copyfile(built, tmp_dest)
        os.replace(tmp_dest, out)
    return out


# ------------------------------------------------------------ native hosts
def libpython_path() -> Path | None:
    """The shared libpython of this interpreter (its soname, e.g. libpython3.11.so.1.0), if it has one."""
    libdirs = [d for d in (sysconfig.get_config_var("LIBDIR"), os.path.join(sys.base_prefix, "lib")) if d]
    multiarch = sysconfig.get_config_var("MULTIARCH")
    if multiarch:
        libdirs.append(os.path.join(sys.base_prefix, "lib", multiarch))
    for name in (sysconfig.get_config_var("INSTSONAME"), sysconfig.get_config_var("LDLIBRARY")):
        if not name or ".so" not in name:
            continue
        for d in libdirs:
            candidate = Path(d) / name
            if candidate.exists():
                return candidate
    return None


def native_env() -> dict[str, str]:
    """Environment variables for a native FMI host that loads this project's PythonFMU FMUs.

    - ``LD_PRELOAD``: the FMUs' binary (PythonFMU's ``libpythonfmu-export``) is not linked
      against libpython; it expects the Python C API in the process. A Python host has it;
      a native host must preload this interpreter's shared libpython (else loading fails
      with ``undefined symbol``).
    - ``PYTHONHOME``: PythonFMU starts the embedded interpreter with the program name
      ``./PythonFMU``, so it cannot derive its prefix from an executable; this points it to
      this installation's standard library (without it, a pyenv Python fails with
      ``No module named 'math'``).
    - ``PYTHONPATH``: this interpreter's site-packages, where numpy is (the FMUs' code
      imports numpy; pythonfmu itself is not needed at run time).
    - ``PYTHONNOUSERSITE``/``PYTHONDONTWRITEBYTECODE``: isolation from a user's site and no
      ``__pycache__`` written into the extracted FMUs.
    """
    env: dict[str, str] = {}
    lib = libpython_path()
    if lib is not None:
        env["LD_PRELOAD"] = str(lib)
    env["PYTHONHOME"] = sys.base_prefix if sys.base_prefix == sys.base_exec_prefix else \
        f"{sys.base_prefix}:{sys.base_exec_prefix}"
    paths = []
    for key in ("purelib", "platlib"):
        p = sysconfig.get_paths()[key]
        if p not in paths:
            paths.append(p)
    import numpy
    np_site = str(Path(numpy.__file__).resolve().parents[1])
    if np_site not in paths:
        paths.append(np_site)
    env["PYTHONPATH"] = os.pathsep.join(paths)
    env["PYTHONNOUSERSITE"] = "1"
    env["PYTHONDONTWRITEBYTECODE"] = "1"
    return env


# ----------------------------------------------------------- command line
def cmd_export_ssp(args) -> int:
    cfg = config_from_args(args, coupling="jacobi")
    path = export_ssp(cfg, args.out, log=lambda m: print(m, file=sys.stderr))
    print(f"wrote {path}: {cfg.controller} on the {cfg.scenario} reference, {cfg.stop_time:g} s at h = {cfg.step:g} s,"
          f" L = {cfg.tde_delay_steps} step(s); matches 'cable-cosim run --coupling jacobi' with the same options")
    return 0


def cmd_export_container(args) -> int:
    cfg = config_from_args(args, coupling="jacobi")
    path = export_container(cfg, args.out, log=lambda m: print(m, file=sys.stderr), mt=args.mt)
    print(f"wrote {path}: container FMU of the loop ({cfg.controller}, {cfg.scenario}), internal step "
          f"{cfg.step:g} s; run it with a communication step that is a multiple of it")
    return 0


def cmd_env(args) -> int:
    env = native_env()
    if "LD_PRELOAD" not in env:
        print("warning: this Python has no shared libpython; a native host cannot load PythonFMU FMUs with it "
              "(use a Python built with --enable-shared)", file=sys.stderr)
    command = list(args.command or [])
    if command and command[0] == "--":
        command = command[1:]
    if command:  # run the host with the environment (replaces this process)
        full = dict(os.environ)
        full.update(env)
        sys.stdout.flush()
        try:
            os.execvpe(command[0], command, full)
        except OSError as exc:
            print(f"error: cannot run {command[0]!r}: {exc}", file=sys.stderr)
            return 127
    for k, v in env.items():
        print(f"export {k}={shlex.quote(v)}" if args.format == "sh" else f"{k}={v}")
    return 0


def register_commands(subparsers) -> None:
    """Add the export-ssp, export-container and env subcommands to cable-cosim's parser."""
    fmt = HelpFormatter
    s = subparsers.add_parser("export-ssp", formatter_class=fmt,
                              help="write the closed loop as an SSP 1.0 archive for other FMI tools")
    add_run_options(s, coupling=False)
    s.add_argument("--out", default="loop.ssp", help="the .ssp file to write")
    s.set_defaults(func=cmd_export_ssp)

    c = subparsers.add_parser("export-container", formatter_class=fmt,
                              help="build one container FMU of the whole loop (fmu-manipulation-toolbox)")
    add_run_options(c, coupling=False)
    c.add_argument("--out", default="loop.fmu", help="the .fmu file to write (its stem is the model identifier)")
    c.add_argument("--mt", action="store_true", help="step the embedded FMUs in threads (same results)")
    c.set_defaults(func=cmd_export_container)

    e = subparsers.add_parser("env", formatter_class=fmt,
                              help="print the environment a native FMI host needs for the PythonFMU FMUs")
    e.add_argument("--format", choices=("sh", "plain"), default="sh",
                   help="sh: export lines for a POSIX shell (eval \"$(cable-cosim env)\"); plain: NAME=VALUE")
    e.add_argument("command", nargs=argparse.REMAINDER,
                   help="instead of printing, run this host command with the environment: "
                        "cable-cosim env -- ./my_host args...")
    e.set_defaults(func=cmd_env)
