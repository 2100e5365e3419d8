"""FMI 3.0 FMU state through the raw C functions: get/set and serialize/deserialize continue bit for bit.

Every FMU, in Step Mode; the sampled-data ones also in Event Mode (a state saved in Event Mode
between the exchange and fmi3UpdateDiscreteStates). A serialized state continues identically in
a fresh instance of another process; a state restores the instance's place in the state machine
(a Terminated instance continues stepping); a state of another FMU, a truncated one and an Event
Mode state in an instance without Event Mode are refused.
"""
from __future__ import annotations

import ctypes
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.integration.fmi3_driver import ERROR, OK, Raw3

pytestmark = pytest.mark.fmu
ROOT = Path(__file__).resolve().parents[2]
NAMES = ("CablePlant", "PidFontsm", "PidNftsm", "Pid", "TdeSmc", "Reference", "TdeDelay")
SAMPLED = ("PidFontsm", "PidNftsm", "Pid", "TdeSmc", "TdeDelay")
H = 1e-3


def inputs(r: Raw3, k: int) -> list[float]:
    return [0.3 * np.sin(0.02 * k * (j + 1)) + 0.01 * j for j in range(len(r.inputs))]


def run(r: Raw3, k0: int, n: int, event_mode: bool) -> list[list[float]]:
    """n exchanges from sample k0 (Event Mode, or set-step-get in Step Mode); the outputs read."""
    rows = []
    for k in range(k0, k0 + n):
        if event_mode:
            rows.append(r.event_exchange(k * H, H, r.inputs, inputs(r, k), r.outputs, enter=k > 0))
        else:
            if r.inputs:
                assert r.set(r.inputs, inputs(r, k)) == OK, r.log
            assert r.step(k * H, H)[0] == OK, r.log
            status, y = r.get(r.outputs)
            assert status == OK, r.log
            rows.append(y)
    return rows


def get_state(r: Raw3) -> ctypes.c_void_p:
    state = ctypes.c_void_p()
    assert r("fmi3GetFMUState", ctypes.byref(state)) == OK, r.log
    return state


def serialize(r: Raw3, state: ctypes.c_void_p) -> bytes:
    size = ctypes.c_size_t()
    assert r("fmi3SerializedFMUStateSize", state, ctypes.byref(size)) == OK, r.log
    buf = (ctypes.c_uint8 * size.value)()
    assert r("fmi3SerializeFMUState", state, buf, size.value) == OK, r.log
    return bytes(buf)


def deserialize(r: Raw3, data: bytes) -> tuple[int, ctypes.c_void_p]:
    state = ctypes.c_void_p()
    buf = (ctypes.c_uint8 * len(data)).from_buffer_copy(data)
    return r("fmi3DeserializeFMUState", buf, len(data), ctypes.byref(state)), state


CASES = [(name, False) for name in NAMES] + [(name, True) for name in SAMPLED]


@pytest.mark.parametrize(("name", "event_mode"), CASES)
def test_get_step_set_step_and_a_serialized_state_continue_bit_for_bit(fmu3_dir, tmp_path, name, event_mode):
    r = Raw3(fmu3_dir / f"{name}.fmu")
    r.start(event_mode=event_mode, stop=1.0)
    assert r.md.coSimulation.canGetAndSetFMUstate and r.md.coSimulation.canSerializeFMUstate
    run(r, 0, 30, event_mode)
    if event_mode:  # mid-exchange: in Event Mode, inputs set, the sample not yet taken
        assert r("fmi3EnterEventMode") == OK and r.set(r.inputs, inputs(r, 30)) == OK
    state = get_state(r)
    data = serialize(r, state)

    def rest() -> list[list[float]]:
        if not event_mode:
            return run(r, 30, 50, False)
        assert r.update()[0] == OK and r("fmi3EnterStepMode") == OK and r.step(30 * H, H)[0] == OK
        return run(r, 31, 49, True)

    first = rest()
    assert first[0] != first[-1], "the outputs never moved: the test would prove nothing"
    for _ in range(2):  # a state can be set again
        assert r("fmi3SetFMUState", state) == OK, r.log
        assert rest() == first
    assert r("fmi3Terminate") == OK and r("fmi3SetFMUState", state) == OK  # back from Terminated
    assert rest() == first
    status, again = deserialize(r, data)
    assert status == OK and r("fmi3SetFMUState", again) == OK and rest() == first
    for s in (state, again):
        assert r("fmi3FreeFMUState", ctypes.byref(s)) == OK and not s
    r.free()
    (tmp_path / "state").write_bytes(data)
    proc = subprocess.run([sys.executable, "-c", CONTINUE, str(fmu3_dir / f"{name}.fmu"), str(tmp_path / "state"),
                           json.dumps(event_mode)], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert json.loads(proc.stdout) == first  # bit for bit: JSON keeps every float's 17 digits


CONTINUE = r"""
import json, pathlib, sys
from tests.integration.fmi3_driver import OK, Raw3
from tests.integration.test_fmi3_state import deserialize, run, H, inputs
path, data, event_mode = sys.argv[1], pathlib.Path(sys.argv[2]).read_bytes(), json.loads(sys.argv[3])
r = Raw3(path)
assert r.instantiate(name="fresh", event_mode=event_mode)
status, state = deserialize(r, data)
assert status == OK and r("fmi3SetFMUState", state) == OK, r.log
if event_mode:
    assert r.update()[0] == OK and r("fmi3EnterStepMode") == OK and r.step(30 * H, H)[0] == OK
    rows = run(r, 31, 49, True)
else:
    rows = run(r, 30, 50, False)
print(json.dumps(rows))
"""


def test_a_state_of_another_fmu_a_truncated_one_and_an_event_mode_one_without_event_mode_are_refused(fmu3_dir):
    a, b = Raw3(fmu3_dir / "PidFontsm.fmu"), Raw3(fmu3_dir / "Pid.fmu")
    a.start(event_mode=True)
    b.start(event_mode=True)
    data = serialize(a, get_state(a))
    assert deserialize(b, data)[0] == ERROR and "another instantiation token" in b.errors()[-1][2]
    b.start(event_mode=True)
    assert deserialize(b, data[:-5])[0] == ERROR and "truncated" in b.errors()[-1][2]
    b.start(event_mode=True)
    assert deserialize(b, b"not a state")[0] == ERROR and "not a serialized state" in b.errors()[-1][2]
    c = Raw3(fmu3_dir / "PidFontsm.fmu")
    c.start(event_mode=False)
    status, state = deserialize(c, data)
    assert status == OK and c("fmi3SetFMUState", state) == ERROR
    assert "saved in Event Mode, and this instance does not use Event Mode" in c.errors()[-1][2]
    plain = Raw3(fmu3_dir / "CablePlant.fmu")
    plain.start()
    assert plain("fmi3SetFMUState", None) == ERROR and "not a state of this library" in plain.errors()[-1][2]
    for r in (a, b, c, plain):
        r.free()
