"""The FMI library's FMI 3.0 layer (fmu_support/native/fmi3_abi.c) in the real FMUs, call by call.

Driven through fmpy's raw FMI 3.0 C functions (tests/integration/fmi3_driver.py), against the
standard's rules (FMI 3.0, sections 2.2, 2.3 and 4.2):

- the state machine: the legal sequences of Step Mode and Event Mode get fmi3OK; a call outside
  its states gets fmi3Error with one message under ``logStatusError`` naming the call and the
  state, after which the instance is Terminated (getters allowed, fmi3Reset recovers it);
- fmi3Get after fmi3Set without fmi3DoStep is refused in Step Mode and allowed in Event Mode;
- fmi3DoStep writes its four outputs whatever happens; eventHandlingNeeded only to an importer
  that uses Event Mode, at a sample instant; a step past stopTime is an error;
- a Python exception is fmi3Error with the exception's type and message, and none is left set;
- fmi3Reset gives a fresh instance; arguments, instantiation and logging as the standard says;
- the library exports every FMI 3.0 function of the standard's header, and the state table has
  one row per function that takes an instance.
"""
from __future__ import annotations

import ctypes
import re
import shutil
import subprocess
from pathlib import Path

import pytest
from fmpy.fmi3 import fmi3Boolean, fmi3Float32, fmi3Float64, fmi3ValueReference

from master.builder import native
from tests.integration.fmi3_driver import ERROR, OK, Raw3

pytestmark = pytest.mark.fmu
NAMES = ("CablePlant", "PidFontsm", "PidNftsm", "Pid", "TdeSmc", "Reference", "TdeDelay")
H = 1e-3
CONTROLLER_INPUTS = [0.3, -0.1, 0.0, 0.1, 0.2, 0.0, 0.1, -0.2, 0.05, 0.0, 1.0, -1.0, 0.5, 0.0]


@pytest.fixture(scope="module")
def ctrl(fmu3_dir):
    r = Raw3(fmu3_dir / "PidFontsm.fmu")
    yield r
    r.free()


@pytest.fixture(scope="module")
def plant(fmu3_dir):
    r = Raw3(fmu3_dir / "CablePlant.fmu")
    yield r
    r.free()


def fresh(r: Raw3, state: str, event_mode: bool = False) -> None:
    """A new instance of ``r`` in ``state``: instantiated, init, event, step, terminated."""
    r.free()
    r.log.clear()
    assert r.instantiate(event_mode=event_mode or state == "event"), r.log
    if state == "instantiated":
        return
    assert r("fmi3EnterInitializationMode", False, 0.0, 0.0, True, 1.0) == OK
    if state == "init":
        return
    assert r("fmi3ExitInitializationMode") == OK
    if state == "terminated":
        assert r("fmi3Terminate") == OK
    r.log.clear()


def one_error(r: Raw3, *words: str, name: str = "raw") -> str:
    """The one message of the last call: an error under logStatusError that starts with the instance's ``name``
    and contains ``words``."""
    assert len(r.log) == 1, r.log
    status, category, message = r.log[0]
    assert status == ERROR and category == "logStatusError", r.log
    assert all(w in message for w in words), (message, words)
    assert message.startswith(f"{name}: " if name else "fmi3")
    r.log.clear()
    return message


def test_the_legal_sequences_of_step_mode_and_event_mode_get_ok(ctrl):
    fresh(ctrl, "instantiated")
    assert ctrl.get(["K_p[1]"])[0] == OK  # start values in Instantiated
    assert ctrl.set(["K_p[1]"], [33.0]) == OK
    assert ctrl("fmi3EnterInitializationMode", False, 0.0, 0.0, True, 1.0) == OK
    assert ctrl.set(ctrl.inputs, CONTROLLER_INPUTS) == OK and ctrl.get(["tau[1]"])[0] == OK
    assert ctrl("fmi3ExitInitializationMode") == OK
    assert ctrl.step(0.0, H)[0] == OK and ctrl.get(["tau[1]"])[0] == OK
    assert ctrl("fmi3Terminate") == OK and ctrl.get(["tau[1]"])[0] == OK  # final values in Terminated
    fresh(ctrl, "event")  # eventModeUsed: fmi3ExitInitializationMode enters Event Mode
    assert ctrl.set(ctrl.inputs, CONTROLLER_INPUTS) == OK
    assert ctrl("fmi3EvaluateDiscreteStates") == OK  # providesEvaluateDiscreteStates="false": ignored
    status, (again, terminate, nominals, values, defined, nxt) = ctrl.update()
    assert status == OK and (again, terminate, nominals, values, defined, nxt) == (False, False, False, False,
                                                                                   True, H)
    tau = ctrl.get(["tau[1]", "tau[2]"])
    assert ctrl.update() == (OK, (False, False, False, False, True, H))  # the sample of t = 0 is taken once
    assert ctrl.get(["tau[1]", "tau[2]"]) == tau
    assert ctrl("fmi3EnterStepMode") == OK
    assert ctrl.step(0.0, H) == (OK, (True, False, False, H))  # the sample of t = h is due
    assert ctrl("fmi3EnterEventMode") == OK and ctrl.update()[1][5] == 2 * H
    assert ctrl("fmi3EnterStepMode") == OK and ctrl.step(H, H)[0] == OK and ctrl("fmi3Terminate") == OK
    assert ctrl.log == []


# (state, call): each is outside the call's states in the standard's state machine
OUTSIDE = [
    ("instantiated", "fmi3DoStep"), ("init", "fmi3DoStep"), ("event", "fmi3DoStep"), ("terminated", "fmi3DoStep"),
    ("step", "fmi3ExitInitializationMode"), ("step", "fmi3EnterInitializationMode"),
    ("init", "fmi3EnterEventMode"), ("step", "fmi3UpdateDiscreteStates"), ("step", "fmi3EnterStepMode"),
    ("instantiated", "fmi3Terminate"), ("terminated", "fmi3Terminate"), ("terminated", "fmi3SetFloat64"),
    ("step", "fmi3ExitConfigurationMode"), ("instantiated", "fmi3EvaluateDiscreteStates"),
]
STATE_NAMES = {"instantiated": "Instantiated", "init": "Initialization Mode", "event": "Event Mode",
               "step": "Step Mode", "terminated": "Terminated"}


def _call(r: Raw3, name: str) -> int:
    if name == "fmi3DoStep":
        return r.step(0.0, H)[0]
    if name == "fmi3UpdateDiscreteStates":
        return r.update()[0]
    if name == "fmi3SetFloat64":
        return r.set(["tau_delayed[1]"], [0.0])
    if name == "fmi3EnterInitializationMode":
        return r(name, False, 0.0, 0.0, False, 0.0)
    return r(name)


@pytest.mark.parametrize(("state", "name"), OUTSIDE)
def test_a_call_outside_its_states_is_an_error_that_terminates_the_instance(ctrl, state, name):
    fresh(ctrl, state)
    assert _call(ctrl, name) == ERROR
    one_error(ctrl, f"{name} is not allowed in {STATE_NAMES[state]} (expected: ")
    # the standard: after fmi3Error the FMU is Terminated; getters serve diagnostics, fmi3Reset starts again
    assert ctrl.step(0.0, H)[0] == ERROR
    one_error(ctrl, "fmi3DoStep is not allowed in Terminated (expected: Step Mode)")
    assert ctrl.get(["tau[1]"])[0] == OK
    assert ctrl("fmi3Reset") == OK
    assert ctrl("fmi3EnterInitializationMode", False, 0.0, 0.0, False, 0.0) == OK
    assert ctrl("fmi3ExitInitializationMode") == OK
    if state == "event":  # an instance that uses Event Mode is there after initialization
        assert ctrl.update()[0] == OK and ctrl("fmi3EnterStepMode") == OK
    assert ctrl.step(0.0, H)[0] == OK and ctrl.log == []


def test_get_after_set_is_refused_in_step_mode_and_allowed_in_event_mode(ctrl, plant):
    fresh(ctrl, "step")
    assert ctrl.get(["tau[1]"])[0] == OK and ctrl.set(ctrl.inputs, CONTROLLER_INPUTS) == OK
    assert ctrl.step(0.0, H)[0] == OK and ctrl.get(["tau[1]"])[0] == OK  # get, set, step, get: the standard's order
    assert ctrl.set(ctrl.inputs, CONTROLLER_INPUTS) == OK
    assert ctrl.get(["tau[1]"])[0] == ERROR
    one_error(ctrl, "fmi3GetFloat64 after an fmi3Set call without fmi3DoStep in between is not allowed in Step Mode",
              "Event Mode")
    fresh(ctrl, "event")
    for k in range(3):
        assert ctrl.set(ctrl.inputs, CONTROLLER_INPUTS) == OK and ctrl.get(["tau[1]"])[0] == OK
        assert ctrl.update()[0] == OK and ctrl("fmi3EnterStepMode") == OK
        assert ctrl.get(["tau[1]"])[0] == OK  # the sets were in Event Mode
        assert ctrl.step(k * H, H)[0] == OK and ctrl("fmi3EnterEventMode") == OK
    fresh(plant, "step")  # the plant too: the rule is the state machine's, not the model's
    assert plant.set(["tau[1]"], [1.0]) == OK and plant.get(["q[1]"])[0] == ERROR
    one_error(plant, "not allowed in Step Mode")


def test_event_mode_needs_an_importer_that_uses_it_and_an_fmu_that_has_it(ctrl, plant):
    fresh(ctrl, "step")  # eventModeUsed = fmi3False
    assert ctrl("fmi3EnterEventMode") == ERROR
    one_error(ctrl, "fmi3EnterEventMode is not allowed: the instance was instantiated with eventModeUsed = fmi3False")
    plant.free()
    plant.log.clear()
    assert plant.instantiate(event_mode=True) is None
    one_error(plant, "eventModeUsed = fmi3True, but CablePlant declares hasEventMode=\"false\"")


def test_do_step_writes_its_four_outputs_whatever_happens(ctrl, plant):
    fresh(ctrl, "step")
    assert ctrl.step(0.0, H) == (OK, (False, False, False, H))  # no Event Mode: no event to handle
    assert ctrl.step(H, 2 * H) == (OK, (False, False, False, 3 * H))  # two samples
    assert ctrl.step(3 * H, 0.5 * H) == (OK, (False, False, False, 3.5 * H))  # a short step at the end of a run
    # errors: the outputs say "terminate", at the FMU's time
    assert ctrl.step(3.5 * H, H) == (ERROR, (False, True, False, 3.5 * H))  # a sample step off the sample grid
    one_error(ctrl, "do_step raised ValueError: a sample step must start at the sample instant t_k = 0.003 s")
    fresh(ctrl, "step")
    assert ctrl.step(0.0, -H) == (ERROR, (False, True, False, 0.0))
    one_error(ctrl, "expected a finite currentCommunicationPoint and a finite communicationStepSize > 0")
    fresh(ctrl, "step")
    assert ctrl.step(0.0, 2.0) == (ERROR, (False, True, False, 0.0))  # stopTime is 1 s
    one_error(ctrl, "ends after the stopTime 1 s")
    fresh(ctrl, "init")
    assert ctrl.step(0.0, H) == (ERROR, (False, True, False, 0.0))
    one_error(ctrl, "not allowed in Initialization Mode")
    fresh(ctrl, "event")
    assert ctrl.update()[0] == OK and ctrl("fmi3EnterStepMode") == OK
    assert ctrl.step(0.0, H) == (OK, (True, False, False, H))  # Event Mode used: the sample of t = h is due
    assert ctrl.step(H, 0.25 * H) == (OK, (False, False, False, 1.25 * H))  # not at a sample instant
    fresh(plant, "step")
    for k in range(3):
        assert plant.step(k * H, H) == (OK, (False, False, False, k * H + H))
    assert ctrl.f["fmi3DoStep"](None, 0.0, H, True, *[ctypes.byref(fmi3Boolean(True)) for _ in range(3)],
                                ctypes.byref(fmi3Float64(-1.0))) == ERROR  # no instance: no message, no crash


def test_a_python_exception_is_fmi3_error_with_its_message_and_none_is_left_set(ctrl):
    occurred = ctypes.pythonapi.PyErr_Occurred
    occurred.restype = ctypes.c_void_p
    fresh(ctrl, "step")
    assert ctrl.set(["q[1]"], [float("nan")]) == OK
    assert ctrl.step(0.0, H)[0] == ERROR
    message = one_error(ctrl, "do_step raised ValueError: input q[1] = nan is not allowed: inputs must be finite")
    assert "\n  File \"" in message and "resources" in message and occurred() is None  # the traceback's last lines
    fresh(ctrl, "step")
    assert ctrl.set(["K_p[1]"], [1.0]) == ERROR  # variability fixed
    one_error(ctrl, "set_float64 raised ValueError: parameter K_p[1] has variability fixed: it can be set only "
                    "before fmi3ExitInitializationMode (call fmi3Reset to change it)")
    fresh(ctrl, "step")
    assert ctrl.set(["tau[1]"], [1.0]) == ERROR
    one_error(ctrl, "tau[1] (valueReference", "is an output: only inputs and parameters can be set")
    fresh(ctrl, "step")
    assert ctrl.set(["time"], [1.0]) == ERROR
    one_error(ctrl, "is an independent: only inputs and parameters can be set")
    assert occurred() is None


def test_reset_gives_a_fresh_instance(ctrl):
    def run(r: Raw3) -> list[list[float]]:
        assert r("fmi3EnterInitializationMode", False, 0.0, 0.0, True, 1.0) == OK
        assert r("fmi3ExitInitializationMode") == OK
        rows = []
        for k in range(20):
            assert r.set(r.inputs, CONTROLLER_INPUTS) == OK and r.step(k * H, H)[0] == OK
            rows.append(r.get(r.outputs)[1])
        return rows

    fresh(ctrl, "instantiated")
    default = ctrl.get(["K_p[1]"])[1]
    first = run(ctrl)
    assert ctrl("fmi3Reset") == OK and ctrl.get(["K_p[1]"])[1] == default
    assert ctrl.set(["K_p[1]"], [3 * default[0]]) == OK  # a parameter changed, then a reset: the default again
    assert ctrl("fmi3Reset") == OK and ctrl.get(["K_p[1]"]) == (OK, default)
    assert run(ctrl) == first and ctrl.log == []
    assert ctrl("fmi3Reset") == OK and ctrl.step(0.0, H)[0] == ERROR  # back in Instantiated
    one_error(ctrl, "not allowed in Instantiated")


def test_arguments_are_checked(ctrl):
    fresh(ctrl, "step")
    out = (fmi3Float64 * 3)()
    assert ctrl("fmi3GetFloat64", ctrl.refs(["tau[1]", "tau[2]"]), 2, out, 3) == ERROR
    one_error(ctrl, "nValues = 3 for nValueReferences = 2: every variable of this FMU is a scalar")
    fresh(ctrl, "step")
    assert ctrl("fmi3GetFloat64", None, 2, None, 2) == ERROR
    one_error(ctrl, "NULL valueReferences or values")
    fresh(ctrl, "step")
    assert ctrl("fmi3GetFloat64", (fmi3ValueReference * 1)(9999), 1, out, 1) == ERROR
    one_error(ctrl, "TypeError: no Float64 variable has valueReference 9999")
    fresh(ctrl, "step")
    assert ctrl.get_int32(["tau[1]"])[0] == ERROR
    one_error(ctrl, "no Int32 variable has valueReference")
    fresh(ctrl, "step")
    f32 = (fmi3Float32 * 1)()
    assert ctrl("fmi3GetFloat32", ctrl.refs([]), 0, f32, 0) == OK  # nothing to get
    assert ctrl("fmi3GetFloat32", ctrl.refs(["tau[1]"]), 1, f32, 1) == ERROR
    one_error(ctrl, "no Float32 variable has valueReference")
    fresh(ctrl, "step")
    assert ctrl("fmi3GetBoolean", ctrl.refs(["tau[1]"]), 1, (fmi3Boolean * 1)(), 1) == ERROR
    one_error(ctrl, "no Boolean variable has valueReference")


@pytest.mark.parametrize(("name", "args", "words"), [
    ("fmi3EnterConfigurationMode", (), "no structural parameters"),
    ("fmi3GetClock", (None, 0, None), "no clocks"),
    ("fmi3GetIntervalDecimal", (None, 0, None, None), "no clocks"),
    ("fmi3GetNumberOfVariableDependencies", (0, None), "providesPerElementDependencies"),
    ("fmi3GetDirectionalDerivative", (None, 0, None, 0, None, 0, None, 0), "providesDirectionalDerivatives"),
    ("fmi3GetAdjointDerivative", (None, 0, None, 0, None, 0, None, 0), "providesAdjointDerivatives"),
    ("fmi3GetOutputDerivatives", (None, 0, None, None, 0), "maxOutputDerivativeOrder"),
    ("fmi3EnterContinuousTimeMode", (), "for Model Exchange"),
    ("fmi3GetNumberOfContinuousStates", (None,), "for Model Exchange"),
    ("fmi3ActivateModelPartition", (0, 0.0), "for Scheduled Execution"),
])
def test_an_unsupported_function_is_an_error_that_says_why(ctrl, name, args, words):
    fresh(ctrl, "step")
    assert ctrl(name, *args) == ERROR
    one_error(ctrl, name, words)


def test_instantiation_refuses_what_it_cannot_serve_with_a_message(ctrl, tmp_path):
    ctrl.free()
    ctrl.log.clear()
    assert ctrl.instantiate(token="{another}") is None
    one_error(ctrl, "instantiationToken '{another}' does not match the token")
    assert ctrl.instantiate(resources=None) is None
    one_error(ctrl, "resourcePath is NULL")
    assert ctrl.instantiate(name="  ") is None
    one_error(ctrl, "instanceName is NULL or blank", name="")
    assert ctrl.instantiate(required=[3]) is None
    one_error(ctrl, "requiredIntermediateVariables")
    empty = tmp_path / "resources"
    empty.mkdir()
    assert ctrl.instantiate(resources=str(empty) + "/") is None
    one_error(ctrl, "cable_cosim_fmu.txt is missing or unreadable")
    fmi2_file = empty / "cable_cosim_fmu.txt"  # the FMI 2.0 layer's resource file: not this layer's
    fmi2_file.write_text("guid=g\nmodelIdentifier=PidFontsm\ncanGetAndSetFMUstate=true\ncanSerializeFMUstate=true\n")
    (empty / "slavemodule.txt").write_text("m")
    assert ctrl.instantiate(resources=str(empty)) is None
    one_error(ctrl, "no instantiationToken")
    for name in ("fmi3InstantiateModelExchange", "fmi3InstantiateScheduledExecution"):
        args = [b"raw", ctrl.md.guid.encode(), b"/", False, True, None, ctrl._logger]
        if name.endswith("ScheduledExecution"):
            args += [ctrl.f[name].argtypes[i]() for i in (7, 8, 9)]
        assert ctrl.f[name](*args) is None
        one_error(ctrl, f"{name}: this FMU supports Co-Simulation only")
    assert ctrl.f["fmi3FreeInstance"](None) is None  # ignored
    assert ctrl.f["fmi3Terminate"](None) == ERROR and ctrl.log == []
    assert ctrl.instantiate(resources="file://" + str(Path(ctrl.unzip) / "resources")) is not None  # a file: URI
    assert ctrl.log == []


def test_logging_follows_logging_on_and_set_debug_logging(ctrl):
    ctrl.free()
    ctrl.log.clear()
    assert ctrl.instantiate(logging=False)
    assert ctrl.step(0.0, H)[0] == ERROR and ctrl.log == []  # loggingOn = fmi3False: the logger is never called
    assert ctrl("fmi3Reset") == OK
    cats = (ctypes.c_char_p * 1)(b"logStatusError")
    assert ctrl("fmi3SetDebugLogging", True, 1, cats) == OK
    assert ctrl.step(0.0, H)[0] == ERROR
    one_error(ctrl, "not allowed in Instantiated")
    assert ctrl("fmi3Reset") == OK
    assert ctrl("fmi3SetDebugLogging", False, 0, None) == OK
    assert ctrl.step(0.0, H)[0] == ERROR and ctrl.log == []
    assert ctrl("fmi3SetDebugLogging", True, 1, (ctypes.c_char_p * 1)(b"logNothing")) == ERROR and ctrl.log == []
    assert ctrl("fmi3SetDebugLogging", True, 0, None) == OK
    assert ctrl("fmi3SetDebugLogging", True, 1, (ctypes.c_char_p * 1)(b"logNothing")) == ERROR
    one_error(ctrl, "category 'logNothing' is not one of the modelDescription's LogCategories")
    ctrl.free()
    ctrl.log.clear()
    assert ctrl.instantiate(name="plant#1")  # '#' starts a value reference in an FMI 3.0 message: it is doubled
    assert ctrl.step(0.0, H)[0] == ERROR
    assert [m.split(":")[0] for _, _, m in ctrl.log] == ["plant##1"]
    ctrl.log.clear()


def test_the_library_exports_every_fmi3_function_of_the_standard_header():
    library = native.export_library()
    readelf = shutil.which("readelf")
    if library is None or readelf is None:
        pytest.skip("no compiled library or no readelf")
    header = (native.fmi_include() / "fmi3Functions.h").read_text()
    declared = sorted(set(re.findall(r"FMI3_Export\s+fmi3\w+TYPE\s+(fmi3\w+);", header)))
    assert len(declared) > 70
    syms = subprocess.run([readelf, "--dyn-syms", "-W", str(library)], capture_output=True, text=True,
                          check=True).stdout
    exported = sorted({ln.split()[-1] for ln in syms.splitlines()
                       if " FUNC " in ln and " GLOBAL " in ln and " UND " not in ln})
    assert [n for n in exported if n.startswith("fmi3")] == declared
    table = (native.SOURCE_DIR / "fmi3_states.h").read_text()
    rows = [name for name, _ in re.findall(r'\{"(fmi3\w+)", (S_[A-Z_| ]+)\}', table)]
    without_instance = {"fmi3GetVersion", "fmi3InstantiateModelExchange", "fmi3InstantiateCoSimulation",
                        "fmi3InstantiateScheduledExecution"}
    assert sorted(rows) == sorted(set(declared) - without_instance) and len(rows) == len(set(rows))
