"""FMI 3.0 misuse never crashes the host and never gets OK: a fuzz of random call sequences, and no leak.

Each FMU runs in its own subprocess (``python -m tests.integration.test_fmi3_misuse fuzz|leak FMU``)
that drives fmpy's raw FMI 3.0 C functions: 2000 sequences instantiate ... free of random calls,
legal and illegal (Event Mode used or not; random value references, unknown ones included; values
including nan, inf and 1e308; random steps and communication points, nValues that do not match;
Event Mode calls; types the FMUs have no variable of; unsupported functions; FMU states, truncated
serializations), with a fixed seed. Whether a call is illegal follows from the FMI 3.0 state
machine (every fmi3Error leaves the instance Terminated), Step Mode's rule of no get after a set
without a step, the variables' causality and variability and the FMUs' documented rules
(fmu_support.sampled, fmu_support.continuous): every illegal call must get a status other than
OK, fmi3DoStep must write its four outputs on every call, and the process must never die by a
signal. The leak check instantiates, steps and frees 2000 times and reads the RSS growth from
/proc/self/status.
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

from tests.integration.test_fmu_misuse import rss_mib

ROOT = Path(__file__).resolve().parents[2]
NAMES = ("CablePlant", "PidFontsm", "PidNftsm", "Pid", "TdeSmc", "Reference", "TdeDelay")
SEQUENCES = 2000
WARM_UP = 1000  # cycles before the RSS is read first: the allocators' arenas grow until about then, by about 1 MiB
SEED = 20300
TOL = 1e-7  # the FMUs' rounding tolerance, in sample periods
STOP_TOL = 1e-9  # the library's: how far past stopTime a step may end, relative
VALUES = (0.0, 0.25, -1.5, 1e-3, 2e-3, 1e308, -1e308, math.nan, math.inf, -math.inf, 1e-300, 3.0, 1e6)
OK = 0
GET_STATES = ("inst", "init", "event", "step", "term")
SET_STATES = ("inst", "init", "event", "step")


class Model:
    """What the FMI 3.0 state machine and the FMU's rules allow, tracked beside the real instance."""

    def __init__(self, md) -> None:
        self.vars = {v.valueReference: v for v in md.modelVariables}
        self.inputs = [v.valueReference for v in md.modelVariables if v.causality == "input"]
        self.sampled = md.coSimulation.hasEventMode
        self.deps = {u.variable.valueReference: [d.valueReference for d in (u.dependencies or [])]
                     for u in md.outputs}
        self.period = next((v.valueReference for v in md.modelVariables if v.name == "sample_period"), None)
        self.fresh(False)

    def fresh(self, event_mode: bool) -> None:
        self.mode, self.emu, self.time, self.t0, self.stop = "inst", event_mode, 0.0, 0.0, None
        self.samples, self.h0, self.h, self.set_in_step = 0, None, 1e-3, False
        self.values = {vr: (float(v.start) if v.type == "Float64" else int(v.start)) if v.start is not None else 0.0
                       for vr, v in self.vars.items()}

    def snapshot(self) -> tuple:
        return (self.mode, self.time, self.t0, self.stop, self.samples, self.h0, self.h, dict(self.values))

    def restore(self, s: tuple) -> None:
        self.mode, self.time, self.t0, self.stop, self.samples, self.h0, self.h, values = s
        self.values, self.set_in_step = dict(values), False

    def due(self) -> bool:
        return abs(self.time - (self.t0 + self.samples * self.h)) <= TOL * self.h

    def taken(self) -> bool:
        return self.t0 + self.samples * self.h - self.time > TOL * self.h

    def inputs_finite(self) -> bool:
        return all(math.isfinite(self.values[vr]) for vr in self.inputs)

    def live_nonfinite(self, vr: int) -> bool:
        return any(not math.isfinite(self.values[d]) for d in self.deps.get(vr, ()))


def step_rule(model: Model, t: float, dt: float) -> str:
    """Why fmi3DoStep(t, dt) is illegal in Step Mode, or "" when it is legal."""
    if not (math.isfinite(t) and math.isfinite(dt) and dt > 0):
        return "step not finite and > 0"
    if model.stop is not None and t + dt > model.stop + STOP_TOL * max(1.0, abs(model.stop)):
        return "past stopTime"
    h = model.h
    tol = TOL * (h if model.sampled else max(dt, model.h0 or 0.0))
    if abs(t - model.time) > tol:
        return "not the FMU's time"
    if not model.inputs_finite():
        return "non-finite input"
    if model.sampled:
        t_k = model.t0 + model.samples * h
        start = t_k - h if model.taken() else t_k
        n = max(1, round(dt / h))
        if abs(dt - n * h) <= TOL * h * n:
            return "" if abs(t - start) <= TOL * h else "not a sample instant"
        if dt > h:
            return "step differs from sample_period"
        if t + dt > start + h + TOL * h:
            return "a short step that ends after the next sample instant"
    return ""


def fuzz(path: str, seed: int, sequences: int) -> dict[str, int]:
    from fmpy.fmi3 import fmi3Boolean, fmi3Float32, fmi3Float64, fmi3Int32, fmi3ValueReference

    from tests.integration.fmi3_driver import Raw3

    raw = Raw3(path)
    raw._log = lambda *args: None  # type: ignore[method-assign]
    from fmpy.fmi3 import fmi3LogMessageCallback
    raw._logger = fmi3LogMessageCallback(raw._log)
    rng = random.Random(seed)
    counts = {"sequences": 0, "calls": 0, "illegal": 0, "non_ok": 0, "illegal_ok": 0, "refused_instantiations": 0}
    model = Model(raw.md)
    f = raw.f
    all_vrs = list(model.vars)
    states: list[tuple[ctypes.c_void_p, tuple]] = []
    failures: list[str] = []

    def call(name, *args):
        counts["calls"] += 1
        return f[name](raw.c, *args)

    def check(what: str, illegal: str, status: int) -> None:
        """Count; any error leaves the instance Terminated, as the standard's state machine says."""
        if status != OK:
            counts["non_ok"] += 1
            model.mode = "term"
        if illegal:
            counts["illegal"] += 1
            if status == OK:
                counts["illegal_ok"] += 1
                failures.append(f"{what}: OK although illegal ({illegal})")

    def rand_vrs(pool):
        n = rng.choice((0, 1, 1, 2, 3))
        return [rng.choice(pool) if rng.random() < 0.85 else rng.choice((len(all_vrs), 999, 2**31))
                for _ in range(n)]

    def n_values(vrs):
        return len(vrs) if rng.random() < 0.9 else len(vrs) + rng.choice((1, -1 if vrs else 2))

    def rand_value():
        return rng.choice(VALUES) if rng.random() < 0.5 else rng.gauss(0.0, 1.0)

    def access_rule(vrs, n, kind, get):
        """Why a getter or setter of ``kind`` is illegal, "" when it is legal."""
        m = model.mode
        if m not in (GET_STATES if get else SET_STATES):
            return "not allowed in this state"
        if n != len(vrs):
            return "nValues differs"
        if get and m == "step" and model.set_in_step:
            return "get after set in Step Mode"
        for vr in vrs:
            var = model.vars.get(vr)
            if var is None or var.type != kind:
                return f"not a {kind}"
            if get and m != "term" and model.live_nonfinite(vr):
                return "an output that depends on a non-finite input"
            if not get and var.causality in ("output", "independent"):
                return "an output or the independent variable"
            if not get and var.causality == "parameter" and m in ("event", "step"):
                return "a fixed parameter after initialization"
        return ""

    for _ in range(sequences):
        counts["sequences"] += 1
        emu = rng.random() < 0.5
        raw.instantiate(event_mode=emu)
        if not raw.c:
            counts["refused_instantiations"] += 1
            if model.sampled or not emu:
                failures.append(f"instantiate(eventModeUsed={emu}) returned NULL")
            emu = False
            raw.instantiate(event_mode=False)
        model.fresh(emu)
        if rng.random() < 0.5:  # half the sequences start legally after initialization
            stop = rng.choice((None, 1.0, 0.01))
            check("enterInitializationMode", "", call("fmi3EnterInitializationMode", False, 0.0, 0.0,
                                                      stop is not None, stop or 0.0))
            check("exitInitializationMode", "", call("fmi3ExitInitializationMode"))
            model.mode, model.stop = ("event" if emu else "step"), stop
            if model.sampled:
                model.h = model.values[model.period]
        for _ in range(rng.randint(3, 30)):
            op = rng.random()
            if model.mode == "term" and rng.random() < 0.1:
                op = 0.87  # an importer recovers: fmi3Reset
            m = model.mode
            if op < 0.05:
                start = rng.choice((0.0, 0.0, 0.25, math.nan))
                stop = rng.choice((None, 1.0, start + 0.004 if math.isfinite(start) else 1.0, -5.0))
                st = call("fmi3EnterInitializationMode", False, 0.0, start, stop is not None,
                          0.0 if stop is None else stop)
                illegal = ("not Instantiated" if m != "inst" else "start not finite" if not math.isfinite(start)
                           else "stop before start" if stop is not None and stop < start else "")
                check("enterInitializationMode", illegal, st)
                if st == OK:
                    model.mode, model.t0, model.time, model.stop = "init", start, start, stop
            elif op < 0.10:
                st = call("fmi3ExitInitializationMode")
                check("exitInitializationMode", "" if m == "init" else "not in Initialization Mode", st)
                if st == OK:
                    model.mode, model.samples = ("event" if model.emu else "step"), 0
                    if model.sampled:
                        model.h = model.values[model.period]
            elif op < 0.15:
                st = call("fmi3EnterEventMode")
                check("enterEventMode", "" if m == "step" and model.emu else "not in Step Mode with eventModeUsed", st)
                if st == OK:
                    model.mode, model.set_in_step = "event", False
            elif op < 0.20:
                flags = [fmi3Boolean() for _ in range(5)]
                nxt = fmi3Float64()
                st = call("fmi3UpdateDiscreteStates", *[ctypes.byref(b) for b in flags], ctypes.byref(nxt))
                illegal = "" if m == "event" else "not in Event Mode"
                if not illegal and model.sampled and model.due() and not model.inputs_finite():
                    illegal = "a sample with a non-finite input"
                check("updateDiscreteStates", illegal, st)
                if st == OK and model.sampled and model.due():
                    model.samples += 1
            elif op < 0.24:
                st = call("fmi3EnterStepMode")
                check("enterStepMode", "" if m == "event" else "not in Event Mode", st)
                if st == OK:
                    model.mode, model.set_in_step = "step", False
            elif op < 0.44:  # doStep
                h = model.h
                t = model.time if rng.random() < 0.8 else rng.choice((model.time - h, model.time + 0.5 * h, -1.0,
                                                                     math.nan, model.time + 1.0))
                dt = rng.choice((h, h, h, h * (1 + 1e-9), 0.5 * h, 2 * h, 1e-13, 0.0, -h, math.inf, math.nan, 50 * h))
                outs = [ctypes.c_uint8(0x5A) for _ in range(3)]
                last = fmi3Float64(-7.25e300)
                null = rng.random() < 0.03
                ptrs = [ctypes.cast(ctypes.byref(b), ctypes.POINTER(fmi3Boolean)) for b in outs]
                if null:
                    ptrs[rng.randrange(3)] = None
                st = call("fmi3DoStep", t, dt, True, *ptrs, ctypes.byref(last))
                before = model.time
                illegal = "not in Step Mode" if m != "step" else ("a NULL output" if null else step_rule(model, t, dt))
                check("doStep", illegal, st)
                written = [b.value for p, b in zip(ptrs, outs) if p is not None]
                if any(v not in (0, 1) for v in written) or last.value == -7.25e300:
                    failures.append(f"doStep left an output unwritten: {written}, {last.value}")
                elif st == OK:
                    event, terminate, early = (b.value for b in outs)
                    if terminate or early or last.value != t + dt or (event and not model.emu):
                        failures.append(f"doStep OK with outputs {event, terminate, early, last.value}")
                elif not null and (outs[1].value != 1 or abs(last.value - before) > TOL * model.h + 1e-15):
                    # the FMU's time, which may differ from the model's by an importer's rounding
                    failures.append(f"doStep {st} with terminate {outs[1].value}, lastSuccessfulTime {last.value}")
                model.set_in_step = False
                if st == OK:
                    if not model.sampled and model.h0 is None:
                        model.h0 = dt
                    n = max(1, round(dt / h))
                    if model.sampled and abs(dt - n * h) <= TOL * h * n:
                        model.samples += n - 1 if model.taken() else n
                        model.time = model.t0 + model.samples * h
                    else:
                        model.time = t + dt
            elif op < 0.58:  # getFloat64
                vrs = rand_vrs(all_vrs)
                n = n_values(vrs)
                arr = (fmi3ValueReference * max(1, len(vrs)))(*[v & 0xFFFFFFFF for v in vrs])
                out = (fmi3Float64 * max(1, n, len(vrs)))()
                st = call("fmi3GetFloat64", arr, len(vrs), out, n)
                check("getFloat64", access_rule(vrs, n, "Float64", True), st)
                if st == OK and m in ("init", "event", "step") and not all(
                        math.isfinite(out[i]) for i in range(len(vrs)) if model.vars[vrs[i]].causality == "output"):
                    failures.append(f"getFloat64 returned a non-finite output with OK: {list(out)}")
            elif op < 0.75:  # setFloat64
                vrs = rand_vrs(all_vrs)
                n = n_values(vrs)
                # sample_period: no value so small that a step would take more than a few hundred samples
                vals = [rng.choice((1e-3, 2e-3, 0.25, -1.0, math.nan)) if i < len(vrs) and vrs[i] == model.period
                        else rand_value() for i in range(max(n, 0))]
                arr = (fmi3ValueReference * max(1, len(vrs)))(*[v & 0xFFFFFFFF for v in vrs])
                st = call("fmi3SetFloat64", arr, len(vrs), (fmi3Float64 * max(1, len(vals)))(*vals), n)
                check("setFloat64", access_rule(vrs, n, "Float64", False), st)
                if st == OK:
                    for v, x in zip(vrs, vals):
                        model.values[v] = x
                    model.set_in_step = model.set_in_step or (m == "step" and bool(vrs))
            elif op < 0.83:  # Int32, Boolean, Float32
                vrs = rand_vrs(all_vrs)
                arr = (fmi3ValueReference * max(1, len(vrs)))(*[v & 0xFFFFFFFF for v in vrs])
                kind = rng.choice(("getI", "setI", "getB", "setB", "getF32"))
                if kind == "getI":
                    st = call("fmi3GetInt32", arr, len(vrs), (fmi3Int32 * max(1, len(vrs)))(), len(vrs))
                    check("getInt32", access_rule(vrs, len(vrs), "Int32", True), st)
                elif kind == "setI":
                    vals = [rng.choice((0, 1, 2, 3, -1, 10**6, 0)) for _ in vrs]
                    st = call("fmi3SetInt32", arr, len(vrs), (fmi3Int32 * max(1, len(vrs)))(*vals), len(vrs))
                    check("setInt32", access_rule(vrs, len(vrs), "Int32", False), st)
                    if st == OK:
                        for v, x in zip(vrs, vals):
                            model.values[v] = x
                        model.set_in_step = model.set_in_step or (m == "step" and bool(vrs))
                else:
                    get = kind != "setB"
                    rule = access_rule([], 0, "-", get)  # the state and Step Mode rules; no variable of the type
                    if kind == "getF32":
                        st = call("fmi3GetFloat32", arr, len(vrs), (fmi3Float32 * max(1, len(vrs)))(), len(vrs))
                    else:
                        fn = "fmi3GetBoolean" if get else "fmi3SetBoolean"
                        st = call(fn, arr, len(vrs), (fmi3Boolean * max(1, len(vrs)))(), len(vrs))
                    check(kind, rule or ("no variable of the type" if vrs else ""), st)
            elif op < 0.86:
                st = call("fmi3Terminate")
                check("terminate", "" if m in ("event", "step") else "not in Event or Step Mode", st)
                if st == OK:
                    model.mode = "term"
            elif op < 0.88:
                st = call("fmi3Reset")
                check("reset", "", st)
                if st == OK:
                    model.fresh(model.emu)
            elif op < 0.90:
                name = rng.choice(("fmi3EnterConfigurationMode", "fmi3ExitConfigurationMode", "fmi3GetClock",
                                   "fmi3GetOutputDerivatives", "fmi3EnterContinuousTimeMode"))
                args = {"fmi3GetClock": (None, 0, None), "fmi3GetOutputDerivatives": (None, 0, None, None, 0)}
                check(name, "not supported", call(name, *args.get(name, ())))
            elif op < 0.94:  # get a state
                s = ctypes.c_void_p()
                st = call("fmi3GetFMUState", ctypes.byref(s))
                check("getFMUState", "", st)
                if st == OK:
                    states.append((s, model.snapshot()))
            elif states:  # set a state, directly or through serialization
                s, snap = rng.choice(states)
                if rng.random() < 0.5:
                    size = ctypes.c_size_t()
                    st = call("fmi3SerializedFMUStateSize", s, ctypes.byref(size))
                    check("serializedFMUStateSize", "", st)
                    if st != OK:
                        continue
                    buf = (ctypes.c_uint8 * size.value)()
                    st = call("fmi3SerializeFMUState", s, buf, size.value)
                    check("serializeFMUState", "", st)
                    if st != OK:
                        continue
                    data = bytearray(bytes(buf))
                    bad = rng.random() < 0.2
                    if bad:
                        data = data[: rng.randrange(len(data))]
                    s2 = ctypes.c_void_p()
                    raw_data = (ctypes.c_uint8 * max(1, len(data))).from_buffer_copy(bytes(data) or b"\0")
                    st = call("fmi3DeserializeFMUState", raw_data, len(data), ctypes.byref(s2))
                    check("deserializeFMUState", "truncated" if bad else "", st)
                    if st != OK:
                        continue
                    states.append((s2, snap))
                    s = s2
                st = call("fmi3SetFMUState", s)
                check("setFMUState", "", st)
                if st == OK:
                    model.restore(snap)
        for s, _ in states:
            call("fmi3FreeFMUState", ctypes.byref(s))
        states.clear()
        raw.free()
    assert f["fmi3DoStep"](None, 0.0, 1e-3, True, None, None, None, None) != OK  # no instance
    shutil.rmtree(raw.unzip, ignore_errors=True)
    for line in failures[:20]:
        print("FAILURE", line)
    counts["failures"] = len(failures)
    return counts


def leak(path: str, cycles: int) -> float:
    """RSS growth (MiB) over ``cycles`` instantiate/initialize/step/terminate/free cycles, after WARM_UP of them."""
    import gc

    from tests.integration.fmi3_driver import OK as ok
    from tests.integration.fmi3_driver import Raw3

    raw = Raw3(path)
    event = bool(raw.md.coSimulation.hasEventMode)

    def cycle() -> None:
        raw.instantiate(event_mode=event)
        raw.init(stop=1.0)
        if event:
            assert raw.update()[0] == ok and raw("fmi3EnterStepMode") == ok
        assert raw.step(0.0, 1e-3)[0] == ok and raw("fmi3Terminate") == ok
        raw.free()

    for _ in range(WARM_UP):
        cycle()
    gc.collect()
    before = rss_mib()
    for _ in range(cycles):
        cycle()
    gc.collect()
    shutil.rmtree(raw.unzip, ignore_errors=True)
    assert raw.errors() == [], raw.errors()[:3]
    return rss_mib() - before


def _worker(kind: str, fmu: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "tests.integration.test_fmi3_misuse", kind, str(fmu)],
                          cwd=ROOT, capture_output=True, text=True, timeout=900)


pytestmark = pytest.mark.fmu


def test_random_fmi3_call_sequences_never_crash_and_never_get_ok_when_illegal(fmu3_dir):
    with ThreadPoolExecutor(max_workers=len(NAMES)) as pool:
        results = dict(zip(NAMES, pool.map(lambda n: _worker("fuzz", fmu3_dir / f"{n}.fmu"), NAMES)))
    report = []
    for name, proc in results.items():
        assert proc.returncode >= 0, f"{name}: died by signal {-proc.returncode}:\n{proc.stderr[-2000:]}"
        assert proc.returncode == 0, f"{name}:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
        counts = dict(item.split("=") for item in proc.stdout.split("COUNTS ")[1].split())
        report.append(f"{name}: " + ", ".join(f"{k} {v}" for k, v in counts.items()) + ", crashes 0")
        assert int(counts["sequences"]) >= SEQUENCES and counts["illegal_ok"] == "0" and counts["failures"] == "0", \
            (report[-1], proc.stdout[-3000:])
        assert int(counts["illegal"]) > 0
    print("\n".join(report))


def test_instantiate_and_free_2000_times_grows_rss_by_less_than_2_mib(fmu3_dir):
    with ThreadPoolExecutor(max_workers=len(NAMES)) as pool:
        results = dict(zip(NAMES, pool.map(lambda n: _worker("leak", fmu3_dir / f"{n}.fmu"), NAMES)))
    report = []
    for name, proc in results.items():
        assert proc.returncode == 0, f"{name}:\n{proc.stderr[-3000:]}"
        growth = float(proc.stdout.split("RSS_GROWTH_MIB ")[1].split()[0])
        report.append(f"{name}: RSS growth {growth:.2f} MiB after 2000 instantiate/step/free cycles")
        assert growth < 2.0, report[-1]
    print("\n".join(report))


if __name__ == "__main__":
    kind, fmu = sys.argv[1], sys.argv[2]
    if kind == "fuzz":
        result = fuzz(fmu, SEED + sum(map(ord, Path(fmu).stem)), SEQUENCES)
        print("COUNTS " + " ".join(f"{k}={v}" for k, v in result.items()))
    else:
        print(f"RSS_GROWTH_MIB {leak(fmu, 2000):.4f}")
    sys.stdout.flush()
    import os
    os._exit(0)
