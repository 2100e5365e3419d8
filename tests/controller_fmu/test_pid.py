"""PID comparison controllers of Table 1 (controller_fmu.pid)."""
from __future__ import annotations

import dataclasses
import random

import pytest

from controller_fmu.base import INPUT_NAMES
from controller_fmu.pid import PRESETS, PidLaw, PidParams
from fmu_support.paramspec import ParameterError

H = 1e-3


def inputs(qd, dqd, ddqd, q, dq, taul, ddql) -> list[float]:
    return [v for pair in (qd, dqd, ddqd, q, dq, taul, ddql) for v in pair]


def test_defaults_and_presets_are_table_1():
    # Table 1: PID 1: K_p = K_i = 10^3 diag(1.5, 1.5), K_d = diag(50, 50);
    #          PID 2: K_p = K_i = 10^3 diag(2, 2),     K_d = diag(20, 20).
    pid1 = dict(K_p=(1500.0, 1500.0), K_i=(1500.0, 1500.0), K_d=(50.0, 50.0))
    pid2 = dict(K_p=(2000.0, 2000.0), K_i=(2000.0, 2000.0), K_d=(20.0, 20.0))
    assert dataclasses.asdict(PidParams()) == pid1
    assert set(PRESETS) == {"pid1", "pid2"}
    assert dataclasses.asdict(PRESETS["pid1"]) == pid1
    assert dataclasses.asdict(PRESETS["pid2"]) == pid2
    assert PidLaw().params == PRESETS["pid1"]


def test_metadata():
    assert PidLaw.name == "pid"
    assert PidLaw.output_names() == ("tau[1]", "tau[2]", "int_e[1]", "int_e[2]")
    for f in dataclasses.fields(PidParams):
        assert f.metadata["description"] and f.metadata["unit"], f.name
    for _base, desc, unit in PidLaw.OUTPUTS:
        assert desc and unit


@pytest.mark.parametrize("changes, name, value", [
    ({"K_p": (-1.0, 1500.0)}, "K_p[1]", "-1.0"),
    ({"K_i": (1500.0, float("nan"))}, "K_i[2]", "nan"),
    ({"K_d": (50.0, float("inf"))}, "K_d[2]", "inf"),
    ({"K_d": (50.0, "x")}, "K_d[2]", "'x'"),
    ({"K_p": (True, 1.0)}, "K_p[1]", "True"),
])
def test_invalid_parameters_raise(changes, name, value):
    with pytest.raises(ParameterError) as info:
        PidParams(**changes)
    assert name in str(info.value) and value in str(info.value)


def test_zero_gains_allowed():
    PidParams(K_i=(0.0, 0.0))


@pytest.mark.parametrize("preset", ["pid1", "pid2"])
def test_first_two_samples_by_hand(preset):
    kp, ki, kd = {"pid1": (1500.0, 1500.0, 50.0), "pid2": (2000.0, 2000.0, 20.0)}[preset]
    law = PidLaw(PRESETS[preset], sample_period=H)
    x0 = inputs((0.0, 0.1), (0.9163, 0.9163), (5.0, 5.0), (-0.0873, 0.2), (1.0472, 0.8),
                (7.0, 8.0), (9.0, 10.0))
    x1 = inputs((0.001, 0.101), (0.9163, 0.9), (5.0, 5.0), (-0.0862, 0.2008), (1.04, 0.81),
                (-7.0, -8.0), (-9.0, -10.0))
    o0 = law.evaluate(x0)
    law.commit()
    o1 = law.evaluate(x1)
    e0 = (0.0873, 0.1 - 0.2)
    de0 = (0.9163 - 1.0472, 0.9163 - 0.8)
    e1 = (0.001 + 0.0862, 0.101 - 0.2008)
    de1 = (0.9163 - 1.04, 0.9 - 0.81)
    for j in (0, 1):
        i0 = H * e0[j]
        i1 = i0 + H * e1[j]
        assert o0[j] == pytest.approx(kp * e0[j] + ki * i0 + kd * de0[j], rel=1e-12)
        assert o0[2 + j] == pytest.approx(i0, rel=1e-12)
        assert o1[j] == pytest.approx(kp * e1[j] + ki * i1 + kd * de1[j], rel=1e-12)
        assert o1[2 + j] == pytest.approx(i1, rel=1e-12)


def test_tde_inputs_ignored():
    law = PidLaw()
    x = inputs((0.1, 0.2), (0.3, 0.4), (0.5, 0.6), (0.0, 0.0), (0.0, 0.0), (0.0, 0.0), (0.0, 0.0))
    y = list(x)
    y[10:14] = [100.0, -100.0, 1e3, -1e3]
    y[4:6] = [99.0, -99.0]  # ddqd is not used either
    assert law.evaluate(x) == law.evaluate(y)


def test_evaluate_is_idempotent():
    rng = random.Random(2)
    a, b = PidLaw(), PidLaw()
    for _ in range(50):
        x = [rng.uniform(-1, 1) for _ in INPUT_NAMES]
        a.evaluate([rng.uniform(-1, 1) for _ in INPUT_NAMES])
        a.evaluate([2.0 * v for v in x])
        assert a.evaluate(x) == b.evaluate(x)
        a.commit()
        b.commit()


def test_commit_before_evaluate_raises_and_reset():
    law = PidLaw()
    with pytest.raises(RuntimeError):
        law.commit()
    x = [0.1 * (i + 1) for i in range(len(INPUT_NAMES))]  # e = qd - q != 0
    first = law.evaluate(x)
    law.commit()
    assert law.evaluate(x) != first
    law.reset()
    assert law.evaluate(x) == first
