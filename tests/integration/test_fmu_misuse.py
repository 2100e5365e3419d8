"""Misuse never crashes the host and never gets OK: a fuzz of random FMI call sequences, and no leak.

Each FMU runs in its own subprocess (``python -m tests.integration.test_fmu_misuse fuzz|leak
FMU``) that drives fmpy's raw FMI C functions: 2000 sequences instantiate ... free of random
calls, legal and illegal (random value references, unknown ones included; values including
nan, inf and 1e308; random steps and communication points; FMU states), with a fixed seed.
Whether a call is illegal follows from the FMI 2.0 state machine, the variables' causality
and variability and the FMUs' documented rules (fmu_support.sampled, fmu_support.continuous):
every illegal call must get a status other than OK, and the process must never die by a signal. The leak check
instantiates and frees 2000 times and reads the RSS growth from /proc/self/status.
"""
from __future__ import annotations

import ctypes
import math
import random
import shutil
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from master.fmi import FmuError, FmuInstance

ROOT = Path(__file__).resolve().parents[2]
NAMES = ("CablePlant", "PidFontsm", "PidNftsm", "Pid", "TdeSmc", "Reference", "TdeDelay")
SEQUENCES = 2000
WARM_UP = 500  # cycles before the RSS is read first: the allocators' arenas grow once, by about 1.5 MiB
SEED = 20260
TOL = 1e-7  # the FMUs' rounding tolerance, in sample periods
VALUES = (0.0, 0.25, -1.5, 1e-3, 2e-3, 1e308, -1e308, math.nan, math.inf, -math.inf, 1e-300, 3.0, 1e6)
OK = 0


class Model:
    """What the FMI state machine and the FMU's rules allow, tracked beside the real instance."""

    def __init__(self, md) -> None:
        self.md = md
        self.vars = {v.valueReference: v for v in md.modelVariables}
        self.inputs = [v for v in md.modelVariables if v.causality == "input"]
        self.sampled = any(v.name == "sample_period" for v in md.modelVariables)
        self.deps = {u.variable.valueReference: [d.valueReference for d in (u.dependencies or [])]
                     for u in md.outputs}
        self.fresh()

    def fresh(self) -> None:
        self.mode, self.setup, self.time, self.t0 = "inst", False, 0.0, 0.0
        self.stop, self.samples, self.h0 = None, 0, None
        self.values = {vr: float(v.start) if v.start is not None and v.type == "Real" else
                       (int(v.start) if v.start is not None else 0.0) for vr, v in self.vars.items()}
        self.h = 1e-3

    def snapshot(self):
        return (self.mode, self.setup, self.time, self.t0, self.stop, self.samples, self.h0, dict(self.values), self.h)

    def restore(self, s) -> None:
        (self.mode, self.setup, self.time, self.t0, self.stop, self.samples, self.h0, values, self.h) = s
        self.values = dict(values)


def fuzz(path: str, seed: int, sequences: int) -> dict[str, int]:
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import (
        FMU2Slave,
        calloc,
        fmi2CallbackAllocateMemoryTYPE,
        fmi2CallbackFreeMemoryTYPE,
        fmi2CallbackFunctions,
        fmi2CallbackLoggerTYPE,
        free,
    )

    md = read_model_description(path)
    unzip = extract(path)
    rng = random.Random(seed)
    counts = {"sequences": 0, "calls": 0, "illegal": 0, "non_ok": 0, "illegal_ok": 0}
    silent = fmi2CallbackLoggerTYPE(lambda *args: None)
    callbacks = fmi2CallbackFunctions()
    callbacks.logger = silent
    callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    slave = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier,
                      instanceName="fuzz")
    f = None
    model = Model(md)
    all_vrs = list(model.vars)
    reals = {vr for vr, v in model.vars.items() if v.type == "Real"}
    ints = {vr for vr, v in model.vars.items() if v.type == "Integer"}
    states: list[tuple[ctypes.c_void_p, tuple]] = []
    failures: list[str] = []

    def call(name, *args):
        counts["calls"] += 1
        return f[name](*args)

    def check(what, illegal, status, model_error_if_illegal=True):
        """Count; on an error, move the model to the error state like the library does."""
        if status != OK:
            counts["non_ok"] += 1
        if illegal:
            counts["illegal"] += 1
            if status == OK:
                counts["illegal_ok"] += 1
                failures.append(f"{what}: OK although illegal ({illegal}) in mode {model.mode}")
            elif model_error_if_illegal:
                model.mode = "error"
        elif status != OK:
            model.mode = "error"  # a legal call the model refused (an invalid parameter, a divergence)

    def rand_vrs(pool):
        n = rng.choice((0, 1, 1, 2, 3))
        return [rng.choice(pool) if rng.random() < 0.85 else rng.choice((len(all_vrs), 999, 2**31))
                for _ in range(n)]

    def rand_value():
        return rng.choice(VALUES) if rng.random() < 0.5 else rng.gauss(0.0, 1.0)

    def live_nonfinite(vr):
        return any(not math.isfinite(model.values[d]) for d in model.deps.get(vr, ()))

    for _ in range(sequences):
        counts["sequences"] += 1
        slave.instantiate(callbacks=callbacks)
        f, c = slave._functions, slave.component
        model.fresh()
        if rng.random() < 0.5:  # half the sequences start legally in step mode
            stop = rng.choice((None, 1.0, 0.01))
            check("setupExperiment", "", call("fmi2SetupExperiment", c, 0, 0.0, 0.0, stop is not None, stop or 0.0))
            check("enterInitializationMode", "", call("fmi2EnterInitializationMode", c))
            check("exitInitializationMode", "", call("fmi2ExitInitializationMode", c))
            model.mode, model.setup, model.stop = "step", True, stop
        for _ in range(rng.randint(3, 30)):
            op = rng.random()
            m = model.mode
            if op < 0.08:  # setupExperiment
                start = rng.choice((0.0, 0.0, 0.25, math.nan))
                stop = rng.choice((None, 1.0, start + 0.004 if math.isfinite(start) else 1.0))
                st = call("fmi2SetupExperiment", c, 0, 0.0, start, stop is not None, stop or 0.0)
                illegal = "not instantiated" if m != "inst" else ("" if math.isfinite(start) else "start not finite")
                check("setupExperiment", illegal, st, model_error_if_illegal=False)
                if st == OK:
                    model.setup, model.t0, model.time, model.stop = True, start, start, stop
            elif op < 0.14:
                st = call("fmi2EnterInitializationMode", c)
                illegal = "" if (m == "inst" and model.setup) else "not instantiated after setup"
                check("enterInitializationMode", illegal, st, False)
                if st == OK:
                    model.mode = "init"
            elif op < 0.20:
                st = call("fmi2ExitInitializationMode", c)
                check("exitInitializationMode", "" if m == "init" else "not in initialization mode", st, False)
                if st == OK:
                    model.mode, model.samples = "step", 0
                    if model.sampled:
                        model.h = next(model.values[vr] for vr, v in model.vars.items() if v.name == "sample_period")
            elif op < 0.45:  # doStep
                h = model.h
                t = model.time if rng.random() < 0.8 else rng.choice((model.time - h, model.time + 0.5 * h, -1.0,
                                                                     math.nan, model.time + 1.0))
                dt = rng.choice((h, h, h, h * (1 + 1e-9), 0.5 * h, 2 * h, 1e-13, 0.0, -h, math.inf, math.nan))
                st = call("fmi2DoStep", c, t, dt, 1)
                illegal = ""
                if m != "step":
                    illegal, model_err = "not in step mode", False
                elif not (math.isfinite(t) and math.isfinite(dt) and dt > 0):
                    illegal, model_err = "step not finite and > 0", False
                else:
                    model_err = True
                    tol = TOL * (h if model.sampled else max(dt, model.h0 or 0.0))
                    if abs(t - model.time) > tol:
                        illegal = "not the FMU's time"
                    elif any(not math.isfinite(model.values[v.valueReference]) for v in model.inputs):
                        illegal = "non-finite input"
                    elif model.sampled:
                        t_k = model.t0 + model.samples * h
                        n = max(1, round(dt / h))  # a whole number of sample periods: n samples
                        if abs(dt - n * h) <= TOL * h * n:
                            illegal = "" if abs(t - t_k) <= TOL * h else "not a sample instant"
                        elif dt > h:
                            illegal = "step differs from sample_period"
                        elif t + dt > t_k + h + TOL * h:
                            illegal = "a short step that ends after the next sample instant"
                        elif model.stop is not None and t + dt > model.stop + TOL * h:
                            illegal = "a short step that ends after the stop time"
                check("doStep", illegal, st, model_err)
                if st == OK:
                    if not model.sampled and model.h0 is None:
                        model.h0 = dt
                    if model.sampled and abs(dt - max(1, round(dt / h)) * h) <= TOL * h * max(1, round(dt / h)):
                        model.samples += max(1, round(dt / h))
                        model.time = model.t0 + model.samples * h
                    else:
                        model.time = t + dt
            elif op < 0.60:  # getReal
                vrs = rand_vrs(all_vrs)
                arr = (ctypes.c_uint * len(vrs))(*[v & 0xFFFFFFFF for v in vrs])
                out = (ctypes.c_double * max(1, len(vrs)))()
                st = call("fmi2GetReal", c, arr, len(vrs), out)
                illegal = ""
                if m == "inst":
                    illegal = "getReal not allowed in instantiated"
                elif any(v not in reals for v in vrs):
                    illegal = "not a Real"
                elif m in ("init", "step") and any(live_nonfinite(v) for v in vrs):
                    illegal = "an output that depends on a non-finite input"
                check("getReal", illegal, st, m != "inst")
                if st == OK and m in ("init", "step") and not all(math.isfinite(out[i]) for i in range(len(vrs))
                                                                 if model.vars[vrs[i]].causality == "output"):
                    failures.append(f"getReal returned a non-finite output with OK: {list(out)}")
            elif op < 0.80:  # setReal
                vrs = rand_vrs(all_vrs)
                vals = [rand_value() for _ in vrs]
                arr = (ctypes.c_uint * len(vrs))(*[v & 0xFFFFFFFF for v in vrs])
                st = call("fmi2SetReal", c, arr, len(vrs), (ctypes.c_double * max(1, len(vrs)))(*vals))
                illegal = ""
                if m not in ("inst", "init", "step"):
                    illegal, model_err = "setReal not allowed", False
                else:
                    model_err = True
                    for v in vrs:
                        var = model.vars.get(v)
                        if var is None or var.type != "Real":
                            illegal = "not a Real"
                        elif var.causality == "output":
                            illegal = "an output"
                        elif var.causality == "parameter" and m == "step":
                            illegal = "a fixed parameter after initialization"
                check("setReal", illegal, st, model_err)
                if st == OK:
                    for v, x in zip(vrs, vals):
                        model.values[v] = x
            elif op < 0.86:  # integers and booleans
                vrs = rand_vrs(all_vrs)
                arr = (ctypes.c_uint * len(vrs))(*[v & 0xFFFFFFFF for v in vrs])
                kind = rng.choice(("getI", "setI", "getB", "setB"))
                if kind == "getI":
                    st = call("fmi2GetInteger", c, arr, len(vrs), (ctypes.c_int * max(1, len(vrs)))())
                    illegal = "not allowed" if m == "inst" else ("not an Integer" if any(v not in ints for v in vrs)
                                                                else "")
                    check("getInteger", illegal, st, m != "inst")
                elif kind == "setI":
                    vals = [rng.choice((0, 1, 2, 3, -1, 10**6, 0)) for _ in vrs]
                    st = call("fmi2SetInteger", c, arr, len(vrs), (ctypes.c_int * max(1, len(vrs)))(*vals))
                    illegal, model_err = "", True
                    if m not in ("inst", "init", "step"):
                        illegal, model_err = "not allowed", False
                    elif any(v not in ints for v in vrs):
                        illegal = "not an Integer"
                    elif vrs and m == "step":
                        illegal = "a fixed parameter after initialization"
                    check("setInteger", illegal, st, model_err)
                    if st == OK:
                        for v, x in zip(vrs, vals):
                            model.values[v] = x
                else:
                    allowed = ("init", "step", "terminated", "error") if kind == "getB" else ("inst", "init", "step")
                    buf = (ctypes.c_int * max(1, len(vrs)))()
                    fn = "fmi2GetBoolean" if kind == "getB" else "fmi2SetBoolean"
                    st = call(fn, c, arr, len(vrs), buf)
                    illegal = "not allowed" if m not in allowed else ("no Boolean variables" if vrs else "")
                    check(fn, illegal, st, m in allowed)
            elif op < 0.89:
                st = call("fmi2Terminate", c)
                illegal = "" if m in ("step", "error") else "terminate not allowed"
                check("terminate", illegal, st, False)
                if st == OK:
                    model.mode = "terminated"
            elif op < 0.91:
                st = call("fmi2Reset", c)
                check("reset", "", st)
                if st == OK:
                    model.fresh()
            elif op < 0.95:  # get a state (and maybe serialize it)
                s = ctypes.c_void_p()
                st = call("fmi2GetFMUstate", c, ctypes.byref(s))
                check("getFMUstate", "", st)
                if st == OK:
                    states.append((s, model.snapshot()))
            elif states:  # set a state, directly or through serialization
                s, snap = rng.choice(states)
                if rng.random() < 0.5:
                    size = ctypes.c_size_t()
                    st = call("fmi2SerializedFMUstateSize", c, s, ctypes.byref(size))
                    check("serializedFMUstateSize", "", st)
                    if st != OK:
                        continue
                    buf = (ctypes.c_char * size.value)()
                    st = call("fmi2SerializeFMUstate", c, s, buf, size.value)
                    check("serializeFMUstate", "", st)
                    if st != OK:
                        continue
                    data = bytearray(buf.raw)
                    bad = rng.random() < 0.2
                    if bad:
                        data = data[: rng.randrange(len(data))]
                    s2 = ctypes.c_void_p()
                    raw = (ctypes.c_char * len(data)).from_buffer(data)
                    st = call("fmi2DeSerializeFMUstate", c, raw, len(data), ctypes.byref(s2))
                    check("deSerializeFMUstate", "truncated" if bad else "", st, False)
                    if st != OK:
                        continue
                    states.append((s2, snap))
                    s = s2
                st = call("fmi2SetFMUstate", c, s)
                check("setFMUstate", "", st)
                if st == OK:
                    model.restore(snap)
        for s, _ in states:
            call("fmi2FreeFMUstate", c, ctypes.byref(s))
        states.clear()
        call("fmi2FreeInstance", c)  # fmpy's freeInstance would also unload the library
    shutil.rmtree(unzip, ignore_errors=True)
    for line in failures[:20]:
        print("FAILURE", line)
    counts["failures"] = len(failures)
    return counts


def rss_mib() -> float:
    """The resident set size after returning the C heap's free memory to the system (glibc malloc_trim)."""
    ctypes.CDLL(None).malloc_trim(0)
    with open("/proc/self/status") as status:
        for line in status:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    raise RuntimeError("no VmRSS in /proc/self/status")


def leak(path: str, cycles: int) -> float:
    """RSS growth (MiB) over ``cycles`` instantiate/initialize/free cycles, after WARM_UP of them.

    fmi2FreeInstance is called directly: fmpy's freeInstance also unloads the library.
    """
    import gc

    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(path)
    unzip = extract(path)
    slave = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier,
                      instanceName="leak")

    def cycle():
        slave.instantiate()
        slave.setupExperiment(startTime=0.0)
        slave.enterInitializationMode()
        slave.exitInitializationMode()
        slave.terminate()
        slave.fmi2FreeInstance(slave.component)  # the library stays loaded

    for _ in range(WARM_UP):
        cycle()
    gc.collect()
    before = rss_mib()
    for _ in range(cycles):
        cycle()
    gc.collect()
    shutil.rmtree(unzip, ignore_errors=True)
    return rss_mib() - before


def _worker(kind: str, fmu: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "tests.integration.test_fmu_misuse", kind, str(fmu)],
                          cwd=ROOT, capture_output=True, text=True, timeout=600)


pytestmark = pytest.mark.fmu


def test_random_fmi_call_sequences_never_crash_and_never_get_ok_when_illegal(fmu_dir):
    with ThreadPoolExecutor(max_workers=len(NAMES)) as pool:
        results = dict(zip(NAMES, pool.map(lambda n: _worker("fuzz", fmu_dir / f"{n}.fmu"), NAMES)))
    report = []
    for name, proc in results.items():
        assert proc.returncode >= 0, f"{name}: died by signal {-proc.returncode}:\n{proc.stderr[-2000:]}"
        assert proc.returncode == 0, f"{name}:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
        counts = dict(item.split("=") for item in proc.stdout.split("COUNTS ")[1].split())
        report.append(f"{name}: " + ", ".join(f"{k} {v}" for k, v in counts.items()) + ", crashes 0")
        assert int(counts["sequences"]) >= SEQUENCES and int(counts["illegal_ok"]) == 0 and counts["failures"] == "0"
        assert int(counts["illegal"]) > 0
    print("\n".join(report))


def test_instantiate_and_free_2000_times_grows_rss_by_less_than_2_mib(fmu_dir):
    with ThreadPoolExecutor(max_workers=len(NAMES)) as pool:
        results = dict(zip(NAMES, pool.map(lambda n: _worker("leak", fmu_dir / f"{n}.fmu"), NAMES)))
    report = []
    for name, proc in results.items():
        assert proc.returncode == 0, f"{name}:\n{proc.stderr[-3000:]}"
        growth = float(proc.stdout.split("RSS_GROWTH_MIB ")[1].split()[0])
        report.append(f"{name}: RSS growth {growth:.2f} MiB after 2000 instantiate/free cycles")
        assert growth < 2.0, report[-1]
    print("\n".join(report))


def test_the_plant_reports_divergence_before_any_inf(fmu_dir):
    inst = FmuInstance(fmu_dir / "CablePlant.fmu", "plant")
    try:
        inst.initialize(0.0, 1.0, {})
        inst.real_port(["tau[1]", "tau[2]"]).values[:] = 1e6
        inst.real_port(["tau[1]", "tau[2]"]).write_from(ctypes.addressof((ctypes.c_double * 2)(1e6, -1e6)))
        outputs = inst.real_port([v.name for v in inst.md.modelVariables if v.causality == "output"])
        with pytest.raises(FmuError, match=r"the plant diverged in the step from t = "):
            for k in range(1000):
                inst.do_step(k * 1e-3, 1e-3)
                assert all(math.isfinite(v) and abs(v) < 1e300 for v in outputs.read())
    finally:
        inst.close()


@pytest.mark.parametrize("t", [0.002, 0.0, -0.001])  # skips, repeats, goes backwards
@pytest.mark.parametrize("name", ["CablePlant", "PidFontsm", "Reference", "TdeDelay"])
def test_a_communication_point_that_is_not_the_fmu_s_time_is_an_error(fmu_dir, name, t):
    inst = FmuInstance(fmu_dir / f"{name}.fmu", name)
    try:
        inst.initialize(0.0, 1.0, {})
        inst.do_step(0.0, 1e-3)
        with pytest.raises(FmuError, match=r"is not the FMU's current time 0.001 s"):
            inst.do_step(t, 1e-3)
    finally:
        inst.close()


@pytest.mark.parametrize(("name", "value", "match"), [
    ("q[2]", math.nan, r"input q\[2\] = nan is not allowed: inputs must be finite \(output tau\[2\] depends on it\)"),
    ("dq[2]", 1e308, r"output tau\[2\] = -?inf is not finite")])
def test_a_controller_output_from_a_bad_input_is_an_error_not_a_stale_value(fmu_dir, name, value, match):
    inst = FmuInstance(fmu_dir / "PidFontsm.fmu", "controller")
    try:
        inst.initialize(0.0, 1.0, {})
        inst.do_step(0.0, 1e-3)
        joint1 = inst.real_port(["tau[1]"]).read()[0]
        port = inst.real_port([name])
        port.values[0] = value
        port.write()
        assert inst.real_port(["tau[1]"]).read()[0] == joint1  # joint 1 does not depend on joint 2's inputs
        with pytest.raises(FmuError, match=match):
            inst.real_port(["tau[2]"]).read()
    finally:
        inst.close()


def test_a_fixed_parameter_set_after_initialization_is_an_error(fmu_dir):
    inst = FmuInstance(fmu_dir / "TdeDelay.fmu", "tde")
    try:
        inst.initialize(0.0, 1.0, {"n_L": 2})
        with pytest.raises(FmuError, match=r"parameter n_L has variability fixed"):
            inst.set_start_values({"n_L": 3})
    finally:
        inst.close()


if __name__ == "__main__":
    kind, fmu = sys.argv[1], sys.argv[2]
    if kind == "fuzz":
        counts = fuzz(fmu, SEED, SEQUENCES)
        print("COUNTS " + " ".join(f"{k}={v}" for k, v in counts.items()), flush=True)
        code = 1 if counts["failures"] else 0
    else:
        print(f"RSS_GROWTH_MIB {leak(fmu, 2000):.3f}", flush=True)
        code = 0
    from master.fmi import hard_exit
    hard_exit(code)
