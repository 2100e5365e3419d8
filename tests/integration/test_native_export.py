"""Our FMI 2.0 export library (fmu_support/native/) in the real FMUs.

The session's FMUs are copied twice: once with our library compiled into a fresh cache
(master.builder.native) as their ``binaries/linux64/<id>.so``, once with PythonFMU 0.7.0's stock
binary (``libpythonfmu-export.so``) there. Then:

- every FMU gives results bit-identical to the stock binary (closed loop through
  master.cosim.run for the plant and the controllers; Reference and TdeDelay stepped
  through fmpy);
- misuse through fmpy's raw FMI functions returns fmi2Error with a categorized log
  message, leaves no Python exception set, and 100 misuses in a row do not kill the
  process (a subprocess that exits normally);
- fmi2Instantiate returns NULL, without a crash, for a missing resources/ folder, a missing
  or malformed resources/cable_cosim_fmu.txt and the other invalid arguments;
- FMU state: unsupported per modelDescription gives fmi2Error; supported, a state
  serialized in one process continues identically in a fresh instance of another;
- a native C host that returns from main (tests/integration/normal_exit_host.c) exits 0
  in every run, and valgrind finds no invalid access in the library or at exit;
- the sources compile without a warning under -Wall -Wextra -Werror (the developers'
  check), while cable-cosim build's compilation has no -Werror;
- every built FMU's resources/cable_cosim_fmu.txt holds its modelDescription's GUID and
  capabilities.
"""
from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import textwrap
import zipfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

from master.builder import native
from master.config import RunSpec
from master.cosim import run

pytestmark = pytest.mark.fmu
HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
FMU_NAMES = ("CablePlant", "PidFontsm", "PidNftsm", "Pid", "TdeSmc", "Reference", "TdeDelay")
FMI2_CS_FUNCTIONS = [f"fmi2{n}" for n in (
    "GetTypesPlatform GetVersion SetDebugLogging Instantiate FreeInstance SetupExperiment EnterInitializationMode "
    "ExitInitializationMode Terminate Reset GetReal GetInteger GetBoolean GetString SetReal SetInteger SetBoolean "
    "SetString GetFMUstate SetFMUstate FreeFMUstate SerializedFMUstateSize SerializeFMUstate DeSerializeFMUstate "
    "GetDirectionalDerivative SetRealInputDerivatives GetRealOutputDerivatives DoStep CancelStep GetStatus "
    "GetRealStatus GetIntegerStatus GetBooleanStatus GetStringStatus").split()]
EXIT_RUNS = 20  # normal exits per FMU, plus DLCLOSE_RUNS that also unload the library
DLCLOSE_RUNS = 3


# ------------------------------------------------------------------ fixtures
@pytest.fixture(scope="module")
def library(tmp_path_factory) -> Path:
    """The library compiled into a fresh cache folder (so that the compile step itself is tested)."""
    if native.compiler() is None:
        pytest.skip("no C compiler: the FMUs keep PythonFMU's stock binary")
    path = native.export_library(tmp_path_factory.mktemp("native_cache"))
    assert path is not None and path.is_file()
    assert native.export_library(path.parent) == path  # cached
    return path


@pytest.fixture(scope="module")
def native_dir(fmu_dir, library, tmp_path_factory) -> Path:
    """Copies of the session's FMUs with our library as their Linux binary."""
    out = tmp_path_factory.mktemp("native_fmus")
    data = library.read_bytes()
    for name in FMU_NAMES:
        dest = out / f"{name}.fmu"
        shutil.copy(fmu_dir / f"{name}.fmu", dest)
        assert native.install_library(dest, data)
        with zipfile.ZipFile(dest) as z, zipfile.ZipFile(fmu_dir / f"{name}.fmu") as s:
            assert z.read(native.linux_member(name)) == data
            assert sorted(z.namelist()) == sorted(s.namelist())
    return out


@pytest.fixture(scope="module")
def stock_dir(fmu_dir, tmp_path_factory) -> Path:
    """Copies of the session's FMUs with PythonFMU 0.7.0's stock binary as their Linux binary."""
    import pythonfmu

    stock = Path(pythonfmu.__file__).resolve().parent / "resources" / "binaries" / "linux64" / "libpythonfmu-export.so"
    out = tmp_path_factory.mktemp("stock_fmus")
    for name in FMU_NAMES:
        dest = out / f"{name}.fmu"
        shutil.copy(fmu_dir / f"{name}.fmu", dest)
        assert native.install_library(dest, stock.read_bytes())
        with zipfile.ZipFile(dest) as z, zipfile.ZipFile(fmu_dir / f"{name}.fmu") as s:
            assert z.read(native.linux_member(name)) == stock.read_bytes() != s.read(native.linux_member(name))
    return out


RAISER = '''
from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real, String
from pythonfmu.enums import Fmi2Status


class Raiser(Fmi2Slave):
    """A test model: y integrates h / x (x == 0 raises ZeroDivisionError in do_step, x < 0 refuses the step)."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.x = 1.0
        self.y = 0.0
        self.n = 0
        self.flag = False
        self.label = "raiser"
        self.register_variable(Real("x", causality=Fmi2Causality.input))
        self.register_variable(Real("y", causality=Fmi2Causality.output))
        self.register_variable(Integer("n", causality=Fmi2Causality.output))
        self.register_variable(Boolean("flag", causality=Fmi2Causality.parameter,
                                       variability=Fmi2Variability.tunable))
        self.register_variable(String("label", causality=Fmi2Causality.parameter,
                                      variability=Fmi2Variability.tunable))

    def do_step(self, current_time, step_size):
        if self.x < 0:
            self.log(f"x = {self.x} must not be negative (100% sure)", Fmi2Status.error)
            return False
        self.n += 1
        self.y = self.y + step_size / self.x
        return True
'''


def _build_raiser(library: Path, tmp: Path, state: bool) -> Path:
    from pythonfmu.builder import FmuBuilder

    script = tmp / "raiser.py"
    script.write_text(RAISER)
    fmu = FmuBuilder.build_FMU(script, dest=tmp, needsExecutionTool=False, canGetAndSetFMUstate=state,
                               canSerializeFMUstate=state)
    sys.modules.pop("raiser", None)
    assert native.install_library(fmu, library.read_bytes())
    return Path(fmu)


@pytest.fixture(scope="module")
def raiser(library, tmp_path_factory) -> Path:
    """A small PythonFMU model that can raise, refuse steps and save its state, with our library."""
    return _build_raiser(library, tmp_path_factory.mktemp("raiser"), state=True)


@pytest.fixture(scope="module")
def raiser_without_state(library, tmp_path_factory) -> Path:
    """The same model declaring canGetAndSetFMUstate="false"."""
    return _build_raiser(library, tmp_path_factory.mktemp("raiser_plain"), state=False)


# ------------------------------------------------------- identical results
def _stock_and_ours(stock_dir, native_dir, name):
    return stock_dir / f"{name}.fmu", native_dir / f"{name}.fmu"


@pytest.mark.parametrize("controller,coupling", [("pid_fontsm", "gauss-seidel"), ("pid_fontsm", "jacobi"),
                                                 ("pid_nftsm", "gauss-seidel"), ("pid1", "gauss-seidel"),
                                                 ("tde_smc", "gauss-seidel")])
def test_closed_loop_is_bit_identical_to_the_stock_library(stock_dir, native_dir, controller, coupling):
    cfg = RunSpec(controller=controller, stop_time=2.0, coupling=coupling)
    stock = run(cfg, stock_dir, progress=False)
    fmu = cfg.controller_spec.fmu
    ours = run(cfg, fmu_paths={"CablePlant": native_dir / "CablePlant.fmu", fmu: native_dir / f"{fmu}.fmu"})
    assert stock.ok and ours.ok, (stock.message, ours.message)
    assert stock.data.shape == ours.data.shape == (2001, len(stock.columns))
    assert np.array_equal(stock.data, ours.data)  # bit for bit (no NaN in an ok run)


def _step_signal_fmu(path, instance, inputs, outputs, n, h=1e-3):
    """Step an FMU through fmpy: set the inputs of row k, read the outputs, step; returns the outputs."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(str(path), validate=False)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    unzip = extract(str(path))
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName=instance)
    rows = []
    try:
        fmu.instantiate()
        fmu.setupExperiment(startTime=0.0, stopTime=n * h)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        for k in range(n + 1):
            if inputs:
                fmu.setReal([vr[name] for name in inputs], [float(inputs[name][k]) for name in inputs])
            rows.append(fmu.getReal([vr[name] for name in outputs]))
            if k < n:
                fmu.doStep(currentCommunicationPoint=k * h, communicationStepSize=h)
        fmu.terminate()
        fmu.freeInstance()
    finally:
        shutil.rmtree(unzip, ignore_errors=True)
    return np.array(rows)


def test_reference_and_tde_delay_are_bit_identical_to_the_stock_library(fmu_dir, stock_dir, native_dir):
    n = 2000
    loop = run(RunSpec(controller="pid_fontsm", stop_time=2.0), str(fmu_dir), progress=False)
    assert loop.ok
    inputs = {f"{b}[{i}]": loop.column(f"{src}.{b}[{i}]") for b, src in (("tau", "controller"), ("dq", "plant"))
              for i in (1, 2)}
    cases = {
        "Reference": ({}, [f"{b}[{i}]" for b in ("qd", "dqd", "ddqd") for i in (1, 2)]),
        "TdeDelay": (inputs, [f"{b}[{i}]" for b in ("tau_delayed", "ddq_delayed") for i in (1, 2)]),
    }
    for name, (ins, outs) in cases.items():
        stock_path, ours_path = _stock_and_ours(stock_dir, native_dir, name)
        stock = _step_signal_fmu(stock_path, name.lower(), ins, outs, n)
        ours = _step_signal_fmu(ours_path, name.lower(), ins, outs, n)
        assert stock.shape == ours.shape == (n + 1, len(outs))
        assert np.array_equal(stock, ours), name
        assert np.ptp(ours, axis=0).max() > 0.0, name  # the signals move


# ------------------------------------------------------------------ misuse
MISUSE = r'''
import ctypes, json, sys
from fmpy import extract, read_model_description
from fmpy.fmi2 import (FMU2Slave, calloc, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, fmi2Real, fmi2ValueReference, free)

args = json.loads(sys.argv[1])
LOG = []


def logger(env, instance, status, category, message):
    LOG.append([instance.decode() if instance else None, status, category.decode() if category else None,
                message.decode("utf-8", "replace") if message else ""])


CB = fmi2CallbackFunctions()
CB.logger = fmi2CallbackLoggerTYPE(logger)
CB.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
CB.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
PyErr_Occurred = ctypes.pythonapi.PyErr_Occurred
PyErr_Occurred.restype = ctypes.c_void_p


class Raw:
    """An instance driven through the raw FMI functions that fmpy loaded (statuses returned, never raised)."""

    def __init__(self, path, name):
        md = read_model_description(path, validate=False)
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(path),
                             modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        self.fmu.instantiate(callbacks=CB, loggingOn=False)
        self.c = self.fmu.component
        self.f = self.fmu._functions

    def __call__(self, name, *a):
        return self.f[name](self.c, *a)

    def reals(self, names):
        return (fmi2ValueReference * len(names))(*[self.vr[n] for n in names])

    def set_real(self, names, values):
        return self("fmi2SetReal", self.reals(names), len(names), (fmi2Real * len(names))(*values))

    def get_real(self, names):
        out = (fmi2Real * len(names))()
        return self("fmi2GetReal", self.reals(names), len(names), out), list(out)

    def prepare(self, mode="step"):
        """Reset, then bring the instance to `mode` (instantiated, init, step, terminated)."""
        assert self("fmi2Reset") == 0
        if mode == "instantiated":
            return
        assert self("fmi2SetupExperiment", 0, 0.0, 0.0, 1, 2.0) == 0
        assert self("fmi2EnterInitializationMode") == 0
        if mode == "init":
            return
        assert self("fmi2ExitInitializationMode") == 0
        if mode == "terminated":
            assert self("fmi2Terminate") == 0


def run_case(name, fn):
    start = len(LOG)
    status = fn()
    assert PyErr_Occurred() is None, f"{name}: a Python exception was left set"
    return {"case": name, "status": status, "log": LOG[start:]}


result = {}
if args["mode"] == "misuse":
    plant = Raw(args["plant"], "plant")
    ctrl = Raw(args["controller"], "controller")
    rz = Raw(args["raiser"], "raiser")
    plain = Raw(args["raiser_plain"], "plain")
    bad_vr = (fmi2ValueReference * 1)(99999)
    one = (fmi2Real * 1)(0.0)

    def set_output():
        plant.prepare("step")
        return plant.set_real(["q[1]"], [1.0])

    def unknown_vr():
        plant.prepare("step")
        return plant("fmi2GetReal", bad_vr, 1, one)

    def unknown_vr_in_error_state():  # getReal stays allowed (diagnostics) and fails again
        return plant("fmi2GetReal", bad_vr, 1, one)

    def raising_step():
        rz.prepare("step")
        assert rz.set_real(["x"], [0.0]) == 0
        return rz("fmi2DoStep", 0.0, 1e-3, 1)

    def refused_step():
        rz.prepare("step")
        assert rz.set_real(["x"], [-1.0]) == 0
        return rz("fmi2DoStep", 0.0, 1e-3, 1)

    def step_in_init_mode():
        ctrl.prepare("init")
        return ctrl("fmi2DoStep", 0.0, 1e-3, 1)

    def step_after_terminate():
        ctrl.prepare("terminated")
        return ctrl("fmi2DoStep", 0.0, 1e-3, 1)

    def null_arrays():
        plant.prepare("step")
        return plant("fmi2GetReal", None, 2, None)

    def null_component():
        return plant.f["fmi2DoStep"](None, 0.0, 1e-3, 1)

    def null_component_get():
        return plant.f["fmi2GetReal"](None, bad_vr, 1, one)

    def state_unsupported():
        plain.prepare("step")
        state = ctypes.c_void_p()
        return plain("fmi2GetFMUstate", ctypes.byref(state))

    cases = [set_output, unknown_vr, unknown_vr_in_error_state, raising_step, refused_step, step_in_init_mode,
             step_after_terminate, null_arrays, null_component, null_component_get, state_unsupported]
    result["cases"] = [run_case(f.__name__, f) for f in cases]
    result["row"] = [run_case(cases[i % len(cases)].__name__, cases[i % len(cases)])["status"] for i in range(100)]

    # the error state: only reset, terminate, free, get and the state functions are accepted
    rz.prepare("step")
    assert rz.set_real(["x"], [0.0]) == 0
    assert rz("fmi2DoStep", 0.0, 1e-3, 1) == 3
    start = len(LOG)
    assert rz.set_real(["x"], [1.0]) == 3
    assert rz("fmi2DoStep", 0.0, 1e-3, 1) == 3
    result["error_state_log"] = LOG[start:]
    status, y = rz.get_real(["y"])
    result["get_in_error_state"] = status
    assert rz("fmi2Terminate") == 0
    rz.prepare("step")  # fmi2Reset recovers
    assert rz.set_real(["x"], [0.5]) == 0
    result["after_reset"] = [rz("fmi2DoStep", 0.0, 1e-3, 1), rz.get_real(["y"])]
    for inst in (plant, ctrl, rz, plain):
        inst.fmu.freeInstance()
    result["categories"] = sorted({str(e[2]) for e in LOG})
    result["instances"] = sorted({str(e[0]) for e in LOG})

elif args["mode"] == "instantiate":
    from fmpy.fmi2 import fmi2CoSimulation, fmi2ModelExchange
    md = read_model_description(args["fmu"], validate=False)
    lib = ctypes.CDLL(args["library"])
    inst = lib.fmi2Instantiate
    inst.restype = ctypes.c_void_p
    inst.argtypes = [ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_char_p, ctypes.c_void_p,
                     ctypes.c_int, ctypes.c_int]
    for case, kind, guid, uri in args["cases"]:
        start = len(LOG)
        kind = fmi2ModelExchange if kind == "me" else fmi2CoSimulation
        c = inst(b"probe", kind, guid.encode(), uri.encode(), ctypes.addressof(CB), 0, 0)
        assert PyErr_Occurred() is None
        result[case] = {"null": c is None, "log": LOG[start:]}
        if c is not None:
            lib.fmi2FreeInstance.argtypes = [ctypes.c_void_p]
            lib.fmi2FreeInstance(c)

elif args["mode"] == "types":
    from fmpy.fmi2 import fmi2Boolean, fmi2Integer, fmi2String
    rz = Raw(args["raiser"], "raiser")
    rz.prepare("step")

    def refs(*names):
        return (fmi2ValueReference * len(names))(*[rz.vr[n] for n in names])

    ints, bools, strs = (fmi2Integer * 1)(), (fmi2Boolean * 1)(), (fmi2String * 2)()
    checks = {}
    checks["set_boolean"] = rz("fmi2SetBoolean", refs("flag"), 1, (fmi2Boolean * 1)(1))
    checks["get_boolean"] = [rz("fmi2GetBoolean", refs("flag"), 1, bools), bools[0]]
    checks["set_string"] = rz("fmi2SetString", refs("label"), 1, (fmi2String * 1)("h\u00e9llo %s".encode()))
    checks["get_string"] = [rz("fmi2GetString", refs("label", "label"), 2, strs),
                            [x.decode() for x in strs]]
    assert rz("fmi2DoStep", 0.0, 1e-3, 1) == 0
    checks["get_integer"] = [rz("fmi2GetInteger", refs("n"), 1, ints), ints[0]]
    checks["nvr_0"] = rz("fmi2GetReal", None, 0, None)
    checks["set_null_string"] = rz("fmi2SetString", refs("label"), 1, (fmi2String * 1)(None))
    rz.prepare("step")
    checks["integer_of_a_real"] = rz("fmi2GetInteger", refs("y"), 1, ints)
    rz.prepare("step")
    checks["set_integer_on_a_real"] = rz("fmi2SetInteger", refs("x"), 1, (fmi2Integer * 1)(3))
    checks["directional_derivative"] = rz("fmi2GetDirectionalDerivative", None, 0, None, 0, None, None)
    checks["cancel_step"] = rz("fmi2CancelStep")
    rz.prepare("step")
    t, flag = ctypes.c_double(), fmi2Boolean()
    checks["status_kinds"] = [rz("fmi2GetRealStatus", 2, ctypes.byref(t)), t.value,
                              rz("fmi2GetBooleanStatus", 3, ctypes.byref(flag)), flag.value,
                              rz("fmi2GetIntegerStatus", 0, ints),
                              rz("fmi2GetStatus", 0, ctypes.byref(ctypes.c_int()))]
    rz.fmu.freeInstance()
    result.update(checks=checks, log=LOG)

elif args["mode"] == "threads":
    import threading
    insts = [Raw(args["raiser"], f"raiser{i}") for i in range(4)]
    out = {}

    def work(i, inst):
        inst.prepare("step")
        assert inst.set_real(["x"], [0.5 + i]) == 0
        for k in range(2000):
            assert inst("fmi2DoStep", k * 1e-3, 1e-3, 1) == 0
            status, y = inst.get_real(["y"])
            assert status == 0
        out[i] = y[0]

    threads = [threading.Thread(target=work, args=(i, inst)) for i, inst in enumerate(insts)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    for inst in insts:
        inst.fmu.freeInstance()
    result.update(y=[out.get(i) for i in range(4)])

elif args["mode"] in ("state", "restore"):
    rz = Raw(args["raiser"], "raiser")
    h = 1e-3

    def steps(t0, n):
        out = []
        for k in range(n):
            assert rz("fmi2DoStep", t0 + k * h, h, 1) == 0
            out.append(rz.get_real(["y"])[1][0])
        return out

    size = ctypes.c_size_t()
    state = ctypes.c_void_p()
    if args["mode"] == "state":
        rz.prepare("step")
        assert rz.set_real(["x"], [0.25]) == 0
        steps(0.0, 5)
        assert rz("fmi2GetFMUstate", ctypes.byref(state)) == 0
        first = steps(5 * h, 5)
        assert rz("fmi2SetFMUstate", state) == 0
        again = steps(5 * h, 5)
        assert rz("fmi2SerializedFMUstateSize", state, ctypes.byref(size)) == 0
        buf = (ctypes.c_char * size.value)()
        assert rz("fmi2SerializeFMUstate", state, buf, size) == 0
        assert rz("fmi2SerializeFMUstate", state, buf, size.value - 1) == 3  # too small
        assert rz("fmi2FreeFMUstate", ctypes.byref(state)) == 0 and not state.value
        result.update(first=first, again=again, serialized=bytes(buf).hex())
    else:
        data = bytes.fromhex(args["serialized"])
        assert rz("fmi2DeSerializeFMUstate", data, len(data) - 1, ctypes.byref(state)) == 3  # truncated
        assert rz("fmi2DeSerializeFMUstate", data, len(data), ctypes.byref(state)) == 0
        assert rz("fmi2SetFMUstate", state) == 0  # a fresh instance, now in step mode at t = 5 h
        t = ctypes.c_double()
        assert rz("fmi2GetRealStatus", 2, ctypes.byref(t)) == 0  # fmi2LastSuccessfulTime
        result.update(time=t.value, continued=steps(5 * h, 5))
        assert rz("fmi2FreeFMUstate", ctypes.byref(state)) == 0
    rz.fmu.freeInstance()

print("RESULT " + json.dumps(result))
sys.exit(0)  # a normal interpreter exit with our library loaded
'''


def _script(tmp_path, mode, **kw) -> dict:
    script = tmp_path / "misuse.py"
    script.write_text(MISUSE)
    proc = subprocess.run([sys.executable, str(script), json.dumps({"mode": mode, **kw})], capture_output=True,
                          text=True, timeout=120, cwd=tmp_path)
    assert proc.returncode == 0, f"exit status {proc.returncode} (negative: a signal)\n{proc.stdout}\n{proc.stderr}"
    line = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")]
    assert line, proc.stdout + proc.stderr
    return json.loads(line[-1][len("RESULT "):])


def test_misuse_returns_error_with_categorized_log_and_the_process_survives(native_dir, raiser, raiser_without_state,
                                                                           tmp_path):
    res = _script(tmp_path, "misuse", plant=str(native_dir / "CablePlant.fmu"),
                  controller=str(native_dir / "PidFontsm.fmu"), raiser=str(raiser),
                  raiser_plain=str(raiser_without_state))
    by_case = {c["case"]: c for c in res["cases"]}
    for name, case in by_case.items():
        assert case["status"] == 3, (name, case)  # fmi2Error, never Fatal
        if name.startswith("null_component"):
            assert case["log"] == []  # no instance, no logger
            continue
        errors = [e for e in case["log"] if e[1] == 3]
        assert errors and all(e[2] == "logStatusError" and e[0] for e in errors), (name, case["log"])
    text = {name: "\n".join(e[3] for e in case["log"]) for name, case in by_case.items()}
    assert "set_real raised TypeError" in text["set_output"]
    assert "get_real raised" in text["unknown_vr"] and "99999" in text["unknown_vr"]
    assert "get_real raised" in text["unknown_vr_in_error_state"]
    assert "do_step raised ZeroDivisionError" in text["raising_step"] and "raiser.py" in text["raising_step"]
    # the model's own message; the logger's message is a printf format, so '%' arrives escaped as '%%'
    assert "must not be negative (100%% sure)" in text["refused_step"]
    assert "do_step returned False" in text["refused_step"]
    assert "not allowed in state 'initialization mode' (expected: step mode)" in text["step_in_init_mode"]
    assert "not allowed in state 'terminated' (expected: step mode)" in text["step_after_terminate"]
    assert "NULL value reference or value array" in text["null_arrays"]
    assert 'canGetAndSetFMUstate="false"' in text["state_unsupported"]
    assert res["row"] == [3] * 100
    assert None not in res["categories"] and "None" not in res["categories"]
    assert "None" not in res["instances"]
    err = "\n".join(e[3] for e in res["error_state_log"])
    assert "fmi2SetReal is not allowed in state 'error'" in err and "fmi2DoStep is not allowed in state 'error'" in err
    assert res["get_in_error_state"] == 0
    assert res["after_reset"] == [0, [0, [2e-3]]]


def test_instantiate_refuses_invalid_arguments_without_a_crash(native_dir, library, tmp_path):
    from fmpy.model_description import read_model_description

    unzip = tmp_path / "PidFontsm"
    with zipfile.ZipFile(native_dir / "PidFontsm.fmu") as z:
        z.extractall(unzip)
    guid = read_model_description(str(native_dir / "PidFontsm.fmu"), validate=False).guid
    resources = unzip / "resources"
    no_module = tmp_path / "no_module"
    shutil.copytree(unzip, no_module)
    (no_module / "resources" / "slavemodule.txt").unlink()
    bad_import = tmp_path / "bad_import"
    shutil.copytree(unzip, bad_import)
    (bad_import / "resources" / "slavemodule.txt").write_text("no_such_module_here")
    no_md = tmp_path / "no_model_description"  # a host that copied only resources/
    shutil.copytree(unzip, no_md)
    (no_md / "modelDescription.xml").unlink()
    lines = [f"guid={guid}", "modelIdentifier=PidFontsm", "canGetAndSetFMUstate=true", "canSerializeFMUstate=true"]
    good = "\n".join(lines).encode() + b"\n"
    # resources/cable_cosim_fmu.txt written by hand: case -> (its text, None to delete it), and the error's text
    hand_written = {
        "crlf_comments_and_unknown_keys": ("# a comment\r\n\r\nfuture=1\r\n" + "\r\n".join(lines)).encode(),
        "no_fmu_resource": None,
        "empty_fmu_resource": b"",
        "no_capability": "\n".join(lines[:3]).encode(),
        "bad_boolean": good.replace(b"canGetAndSetFMUstate=true", b"canGetAndSetFMUstate=yes"),
        "twice": good + f"guid={guid}\n".encode(),
        "not_key_value": b"# the next line is not key=value\n" + good.replace(b"modelIdentifier=", b"modelIdentifier "),
        "empty_guid": good.replace(f"guid={guid}".encode(), b"guid="),
        "binary": bytes(range(256)),
        "huge": good + b"#" * 70000,
    }
    broken = {"no_fmu_resource": "cable_cosim_fmu.txt is missing", "empty_fmu_resource": "cable_cosim_fmu.txt: no guid",
              "no_capability": "cable_cosim_fmu.txt: no canSerializeFMUstate",
              "bad_boolean": "line 3: canGetAndSetFMUstate is 'yes', expected true or false",
              "twice": "line 5: guid is given twice", "not_key_value": "line 3: expected key=value",
              "empty_guid": "line 1: guid is empty", "binary": "contains a NUL byte", "huge": "larger than 64 KiB"}
    for case, text in hand_written.items():
        shutil.copytree(unzip, tmp_path / case)
        if text is None:
            (tmp_path / case / "resources" / "cable_cosim_fmu.txt").unlink()
        else:
            (tmp_path / case / "resources" / "cable_cosim_fmu.txt").write_bytes(text)
    # the valid case first (it loads the slave module), the missing folder last
    missing = tmp_path / "missing"
    shutil.copytree(unzip, missing)
    shutil.rmtree(missing / "resources")
    cases = [
        ["valid", "cs", guid, resources.as_uri()],
        ["no_model_description", "cs", guid, (no_md / "resources").as_uri()],
        ["model_exchange", "me", guid, resources.as_uri()],
        ["wrong_guid", "cs", "{not-the-guid}", resources.as_uri()],
        ["not_a_file_uri", "cs", guid, "http://example.org/resources"],
        ["no_slavemodule", "cs", guid, (no_module / "resources").as_uri()],
        ["import_fails", "cs", guid, (bad_import / "resources").as_uri()],
        *[[case, "cs", guid, (tmp_path / case / "resources").as_uri()] for case in hand_written],
        ["no_resources", "cs", guid, (missing / "resources").as_uri()],
    ]
    res = _script(tmp_path, "instantiate", fmu=str(native_dir / "PidFontsm.fmu"),
                  library=str(unzip / "binaries" / "linux64" / "PidFontsm.so"), cases=cases)
    assert res["valid"]["null"] is False
    assert res["no_model_description"]["null"] is False  # the library reads nothing outside resources/
    assert res["crlf_comments_and_unknown_keys"]["null"] is False
    expected = {"model_exchange": "co-simulation only", "wrong_guid": f"does not match the GUID '{guid}' of PidFontsm",
                "not_a_file_uri": "is not a file: URI", "no_slavemodule": "slavemodule.txt is missing",
                "import_fails": "ModuleNotFoundError", "no_resources": "does not exist",
                **broken}
    for case, needle in expected.items():
        r = res[case]
        assert r["null"] is True, case
        assert any(needle in e[3] and e[2] == "logStatusError" and e[1] == 3 for e in r["log"]), (case, r["log"])


def test_integer_boolean_string_values_and_unsupported_functions(raiser, tmp_path):
    res = _script(tmp_path, "types", raiser=str(raiser))
    c = res["checks"]
    assert c["set_boolean"] == 0 and c["get_boolean"] == [0, 1]
    assert c["set_string"] == 0 and c["get_string"] == [0, ["h\u00e9llo %s", "h\u00e9llo %s"]]
    assert c["get_integer"] == [0, 1]
    assert c["nvr_0"] == 0
    assert c["set_null_string"] == 3
    assert c["integer_of_a_real"] == 3 and c["set_integer_on_a_real"] == 3
    assert c["directional_derivative"] == 3 and c["cancel_step"] == 3
    assert c["status_kinds"] == [0, 0.0, 0, 0, 2, 2]  # last successful time, not terminated, two Discards
    text = "\n".join(e[3] for e in res["log"])
    assert "value[0] is NULL" in text and "is not of type Integer" in text
    assert "fmi2GetDirectionalDerivative is not supported" in text
    assert all(e[2] for e in res["log"])


def test_instances_stepped_from_several_threads_at_once(raiser, tmp_path):
    res = _script(tmp_path, "threads", raiser=str(raiser))
    expected = []
    for i in range(4):
        y = 0.0
        for _ in range(2000):
            y = y + 1e-3 / (0.5 + i)
        expected.append(y)
    assert res["y"] == expected


def test_library_is_not_linked_to_libpython_and_exports_only_fmi_functions(library):
    readelf = shutil.which("readelf")
    if readelf is None:  # pragma: no cover - binutils comes with gcc
        pytest.skip("readelf is not installed")
    dyn = subprocess.run([readelf, "-d", str(library)], capture_output=True, text=True, check=True).stdout
    needed = re.findall(r"\(NEEDED\)\s+Shared library: \[(.+?)\]", dyn)
    assert needed and not [n for n in needed if "python" in n], needed
    syms = subprocess.run([readelf, "--dyn-syms", "-W", str(library)], capture_output=True, text=True,
                          check=True).stdout
    exported = sorted({ln.split()[-1] for ln in syms.splitlines()
                       if " FUNC " in ln and " GLOBAL " in ln and " UND " not in ln})
    assert exported and all(name.startswith(("fmi2", "fmi3")) for name in exported), exported
    assert [n for n in exported if n.startswith("fmi2")] == sorted(FMI2_CS_FUNCTIONS)  # fmi3: test_fmi3_library.py


def test_the_state_table_has_one_row_per_fmi_function_with_a_component():
    table = (native.SOURCE_DIR / "fmi2_states.h").read_text()
    rows = re.findall(r'\{"(fmi2\w+)", (M_[A-Z_| ]+)\}', table)
    without_component = {"fmi2GetTypesPlatform", "fmi2GetVersion", "fmi2Instantiate"}
    assert sorted(name for name, _ in rows) == sorted(set(FMI2_CS_FUNCTIONS) - without_component)
    assert dict(rows)["fmi2DoStep"] == "M_STEP" and dict(rows)["fmi2Terminate"] == "M_STEP | M_ERROR"


def test_fmu_state_survives_serialization_into_a_fresh_instance_in_another_process(raiser, tmp_path):
    saved = _script(tmp_path, "state", raiser=str(raiser))
    assert saved["first"] == saved["again"]  # get, step, set, step: the same continuation
    assert len(set(saved["first"])) == 5
    restored = _script(tmp_path, "restore", raiser=str(raiser), serialized=saved["serialized"])
    assert restored["time"] == 5e-3
    assert restored["continued"] == saved["first"]


# --------------------------------------------------------------- native host
def _env() -> dict[str, str]:
    from master.export.host import native_env

    env = {"PATH": os.environ.get("PATH", "/usr/bin:/bin"), **native_env()}
    assert "LD_PRELOAD" in env, "no shared libpython found for a native host"
    return env


@pytest.fixture(scope="module")
def exit_host(tmp_path_factory) -> Path:
    gcc = native.compiler()
    if gcc is None:  # pragma: no cover - the library fixture skips first
        pytest.skip("no C compiler")
    exe = tmp_path_factory.mktemp("exit_host") / "normal_exit_host"
    proc = subprocess.run([gcc, "-O1", "-Wall", "-Wextra", "-Werror", "-o", str(exe), str(HERE / "normal_exit_host.c"),
                           "-ldl"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    return exe


def host_args(fmu: Path, unzip: Path, n_steps: int = 100) -> list[str]:
    """normal_exit_host's arguments for an FMU extracted to ``unzip`` (outputs read after each step)."""
    from fmpy import read_model_description

    if not unzip.exists():
        with zipfile.ZipFile(fmu) as z:
            z.extractall(unzip)
    md = read_model_description(str(fmu), validate=False)
    outs = ",".join(str(v.valueReference) for v in md.modelVariables if v.causality == "output")
    lib = unzip / "binaries" / "linux64" / f"{md.coSimulation.modelIdentifier}.so"
    return [str(lib), md.guid, (unzip / "resources").as_uri(), str(n_steps), "0.001", outs]


def exit_statuses(host: Path, fmus: dict[str, Path], tmp: Path, runs: int, extra: tuple[str, ...] = ()):
    """{FMU: [exit status of each run]} of the host, the runs in parallel."""
    jobs = [(name, host_args(fmu, tmp / name)) for name, fmu in fmus.items() for _ in range(runs)]
    env = _env()

    def one(job):
        name, args = job
        proc = subprocess.run([str(host), *args, *extra], capture_output=True, text=True, env=env, timeout=120)
        ok = proc.returncode != 0 or proc.stdout.startswith("done t=0.1")
        return name, proc.returncode if ok else -999, proc.stderr[-400:]

    out: dict[str, list[int]] = {name: [] for name in fmus}
    errors = {}
    with ThreadPoolExecutor(max_workers=max(2, os.cpu_count() or 2)) as pool:
        for name, code, err in pool.map(one, jobs):
            out[name].append(code)
            if code != 0:
                errors[name] = err
    return out, errors


def test_native_host_returning_from_main_exits_0_every_time(native_dir, exit_host, tmp_path):
    fmus = {name: native_dir / f"{name}.fmu" for name in FMU_NAMES}
    plain, errors = exit_statuses(exit_host, fmus, tmp_path, EXIT_RUNS)
    unload, errors2 = exit_statuses(exit_host, fmus, tmp_path, DLCLOSE_RUNS, ("dlclose",))
    counts = {name: (plain[name].count(0), unload[name].count(0)) for name in FMU_NAMES}
    print(f"\nnormal exits with our library (of {EXIT_RUNS} / of {DLCLOSE_RUNS} with dlclose): {counts}")
    assert all(codes == [0] * EXIT_RUNS for codes in plain.values()), (plain, errors)
    assert all(codes == [0] * DLCLOSE_RUNS for codes in unload.values()), (unload, errors2)


VALGRIND_ERROR = re.compile(r"^==\d+== (Invalid (read|write|free)|Mismatched free|Source and destination overlap)")


def valgrind_findings(log: str, library_path: str) -> list[str]:
    """The valgrind error blocks that involve the FMU library or happen in the exit handlers."""
    blocks, current = [], []
    for line in log.splitlines():
        if VALGRIND_ERROR.match(line):
            current = [line]
            blocks.append(current)
        elif current and re.match(r"^==\d+==\s+\S", line):
            current.append(line)
        else:
            current = []
    hits = []
    for block in blocks:
        text = "\n".join(block)
        if len(block) > 1 and "(dl-load.c:" in block[1] and "__run_exit_handlers" not in text:
            continue  # the dynamic loader's word-wise strncmp while Python dlopens an extension: valgrind noise
        if library_path in text or "__run_exit_handlers" in text or "_dl_fini" in text:
            hits.append(text)
    return hits


def test_valgrind_finds_no_invalid_access_in_the_library_or_at_exit(native_dir, exit_host, tmp_path):
    valgrind = shutil.which("valgrind")
    if valgrind is None:
        pytest.skip("valgrind is not installed (apt-get install -y valgrind)")
    args = host_args(native_dir / "PidFontsm.fmu", tmp_path / "PidFontsm", n_steps=20)
    env = {**_env(), "PYTHONMALLOC": "malloc"}
    proc = subprocess.run([valgrind, "--num-callers=40", "--errors-for-leak-kinds=none", str(exit_host), *args],
                          capture_output=True, text=True, env=env, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "done t=0.02" in proc.stdout
    assert "ERROR SUMMARY" in proc.stderr
    hits = valgrind_findings(proc.stderr, args[0])
    assert hits == [], "\n\n".join(hits)


def test_valgrind_parser_sees_the_stock_library_defect():
    """The parser flags the kind of report that PythonFMU 0.7.0's binary produces at exit."""
    log = textwrap.dedent("""\
        ==1== Invalid read of size 4
        ==1==    at 0x5508865: finalizePythonInterpreter (in /x/binaries/linux64/PidFontsm.so)
        ==1==    by 0x400486D: _dl_fini (dl-fini.c:114)
        ==1==    by 0x4E5355C: __run_exit_handlers (exit.c:116)
        ==1==
        ==1== Invalid read of size 8
        ==1==    at 0x4023C6C: strncmp (strcmp-sse2.S:160)
        ==1==    by 0x4004BEE: is_dst (dl-load.c:216)
        ==1==
        """)
    hits = valgrind_findings(log, "/x/binaries/linux64/PidFontsm.so")
    assert len(hits) == 1 and "finalizePythonInterpreter" in hits[0]


# ----------------------------------------------------------------- helpers
def test_export_library_without_a_compiler_warns_once_and_returns_none(monkeypatch, tmp_path, capsys):
    monkeypatch.setenv("CC", "")
    monkeypatch.setattr(native.shutil, "which", lambda name: None)
    native._compiled.cache_clear()
    native._warned.clear()
    try:
        assert native.export_library(tmp_path) is None
        assert native.library_bytes(tmp_path) is None
        assert native.install_library(tmp_path / "any.fmu") is False
    finally:
        native._compiled.cache_clear()
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [native.NO_COMPILER]


def _toolchain():
    cc, py_inc, fmi_inc = native.compiler(), native.python_include(), native.fmi_include()
    if cc is None or py_inc is None or fmi_inc is None:
        pytest.skip("no C compiler, Python headers or FMI headers")
    return cc, py_inc, fmi_inc


def test_the_library_compiles_without_a_warning(tmp_path):
    """The developers' check: every source with -Wall -Wextra -Wmissing-prototypes -Werror."""
    cmd = native.compile_command(*_toolchain(), tmp_path / "strict.so", strict=True)
    assert {"-Wall", "-Wextra", "-Werror"} <= set(cmd)
    assert [Path(a).name for a in cmd if a.endswith(".c")] == [f.name for f in native.sources() if f.suffix == ".c"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr


def test_a_compiler_warning_fails_the_developers_check_but_not_the_users_build(tmp_path, monkeypatch):
    """A warning (here a #warning line in a copy of the sources) is an error only in the strict build."""
    toolchain = _toolchain()
    copy = tmp_path / "native"
    shutil.copytree(native.SOURCE_DIR, copy)
    with (copy / "log_queue.c").open("a") as f:
        f.write('#warning "a warning that a newer compiler might give"\n')
    monkeypatch.setattr(native, "SOURCE_DIR", copy)
    native._compiled.cache_clear()
    try:
        strict = subprocess.run(native.compile_command(*toolchain, tmp_path / "strict.so", strict=True),
                                capture_output=True, text=True, timeout=300)
        assert strict.returncode != 0 and "a warning that a newer compiler might give" in strict.stderr
        built = native.export_library(tmp_path / "cache")  # cable-cosim build's compilation
        assert built is not None and built.is_file()
    finally:
        native._compiled.cache_clear()
    assert "-Werror" not in native.FLAGS


def _resource_lines(text: bytes) -> dict[str, str]:
    lines = [ln for ln in text.decode().splitlines() if ln and not ln.startswith("#")]
    return dict(ln.split("=", 1) for ln in lines)


def test_every_fmu_carries_its_model_descriptions_guid_and_capabilities(fmu_dir):
    """resources/cable_cosim_fmu.txt holds what fmpy reads from the final modelDescription.xml."""
    from fmpy import read_model_description

    from master.builder.stamp import verify_fmu

    for name in FMU_NAMES:
        path = fmu_dir / f"{name}.fmu"
        md = read_model_description(str(path), validate=False)
        with zipfile.ZipFile(path) as z:
            values = _resource_lines(z.read(native.RESOURCE))
        assert md.coSimulation.modelIdentifier == name
        assert md.coSimulation.canGetAndSetFMUstate and md.coSimulation.canSerializeFMUstate
        assert values == {"guid": md.guid, "modelIdentifier": name, "canGetAndSetFMUstate": "true",
                          "canSerializeFMUstate": "true"}, name
        assert verify_fmu(path) is None  # the resource is part of the hashed content


def test_fmu_resource_takes_the_capabilities_as_declared_and_refuses_what_a_line_cannot_hold():
    md = b'<fmiModelDescription fmiVersion="2.0" guid="{g-1}"><CoSimulation modelIdentifier="M" ' \
         b'canGetAndSetFMUstate="1"/></fmiModelDescription>'
    assert _resource_lines(native.fmu_resource(md)) == {"guid": "{g-1}", "modelIdentifier": "M",
                                                        "canGetAndSetFMUstate": "true",
                                                        "canSerializeFMUstate": "false"}
    with pytest.raises(ValueError, match="guid"):
        native.fmu_resource(md.replace(b"{g-1}", b"{g&#10;1}"))  # a newline in the GUID
    with pytest.raises(ValueError, match="canGetAndSetFMUstate='yes'"):
        native.fmu_resource(md.replace(b'"1"', b'"yes"'))
    with pytest.raises(ValueError, match="CoSimulation"):
        native.fmu_resource(b'<fmiModelDescription fmiVersion="2.0" guid="g"/>')
