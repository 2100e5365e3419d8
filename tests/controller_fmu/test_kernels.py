"""The laws' two runs of one fast form: compiled (numba.pycc, as the FMUs carry it) and Python.

Every law, with its Table 1 parameters and with parameter sets that reach the other branches,
must give the same outputs in both forms over a few thousand samples (within 1e-12 of each
output's largest magnitude over the run, or of 1): the arithmetic is the same but for the
order of the Grunwald-Letnikov dot products, which the two implementations of the past part
sum differently (by rounding: about sqrt(M) u sum_j |w_j f_j| for M terms, u = 2^-53). A
law's state saved in one form continues in the other.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from controller_fmu import kernels
from controller_fmu.base import N_INPUTS
from controller_fmu.fractional import GrunwaldLetnikov, gl_storage
from controller_fmu.pid import PRESETS, PidLaw
from controller_fmu.pid_fontsm import PidFontsmLaw, PidFontsmParams
from controller_fmu.pid_nftsm import PidNftsmLaw, PidNftsmParams
from controller_fmu.tde_smc import TdeSmcLaw, TdeSmcParams
from fmu_support.compiled import load

H = 1e-3
U = 2.0 ** -53  # unit roundoff
TOL = 1e-12  # relative to max(1, the output's largest magnitude)
N = 3000

CASES = {
    "pid_fontsm_table_1": (PidFontsmLaw, PidFontsmParams()),
    "pid_fontsm_orders_window_bounds": (PidFontsmLaw, dataclasses.replace(
        PidFontsmParams(), memory_length=37, b_1=(0.3, 0.6), b_2=(0.5, 0.2), c_1=(0.5, 0.9), c_2=(0.7, 0.3),
        K_i=(2.0, 3.0), k_1_max=(1.5, 3.0), Phi=(5.0, 0.2))),
    "pid_fontsm_window_1": (PidFontsmLaw, dataclasses.replace(PidFontsmParams(), memory_length=1)),
    "pid_nftsm_table_1": (PidNftsmLaw, PidNftsmParams()),
    "pid_nftsm_printed": (PidNftsmLaw, PidNftsmParams(printed_form=1, c_bar_1=(1.5, 1.3), c_bar_2=(1.5, 1.1))),
    "pid1": (PidLaw, PRESETS["pid1"]),
    "pid2": (PidLaw, PRESETS["pid2"]),
    "tde_smc_table_1": (TdeSmcLaw, TdeSmcParams()),
}


def random_inputs(seed, n=N):
    """Smooth-ish references, positions near them, and every 7th sample with e = 0 and de = 0 exactly."""
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(n, 14))
    x[:, 0:2] = np.cumsum(rng.normal(size=(n, 2)) * 0.01, axis=0)
    x[:, 6:8] = x[:, 0:2] + rng.normal(size=(n, 2)) * 0.05
    x[::7, 6:8] = x[::7, 0:2]
    x[::7, 8:10] = x[::7, 2:4]
    return x.tolist()


def run(law, xs):
    out = np.empty((len(xs), len(law.output_names())))
    for k, x in enumerate(xs):
        out[k] = law.evaluate(x)
        law.commit()
    return out


def assert_close(compiled, python):
    assert np.all(np.abs(compiled - python) <= TOL * np.maximum(1.0, np.abs(python).max(axis=0)))


@pytest.mark.parametrize("case", list(CASES), ids=str)
def test_compiled_law_gives_the_python_form_outputs(fast, case):
    law_cls, params = CASES[case]
    xs = random_inputs(list(CASES).index(case))
    python = run(law_cls(params, H, fast=kernels), xs)
    compiled = run(law_cls(params, H, fast=fast), xs)
    assert np.all(np.isfinite(python))
    assert_close(compiled, python)
    if law_cls is not PidFontsmLaw:  # no dot product: the same arithmetic, bit for bit
        assert np.array_equal(compiled, python)


@pytest.mark.parametrize("case", list(CASES), ids=str)
def test_a_state_continues_in_either_form(fast, case):
    """get_state of one form, set in a fresh law of either form: the same next outputs as going on."""
    law_cls, params = CASES[case]
    xs = random_inputs(7)
    for saver, loader in ((kernels, kernels), (fast, fast), (kernels, fast), (fast, kernels)):
        a = law_cls(params, H, fast=saver)
        run(a, xs[:1500])
        a.evaluate(xs[1500])  # saved with a pending sample
        state = a.get_state()
        b = law_cls(params, H, fast=loader)
        b.set_state(state)
        b.commit()
        a.commit()
        rest_a, rest_b = run(a, xs[1501:]), run(b, xs[1501:])
        if saver is loader:
            assert np.array_equal(rest_a, rest_b)
        else:
            assert_close(rest_b, rest_a)
        b.set_state(state)  # a state stays valid: it can be set again
        b.commit()
        assert np.array_equal(run(b, xs[1501:]), rest_b)


def test_the_compiled_law_refuses_a_wrong_number_of_inputs(fast):
    """The compiled kernels do not check their arguments: the law does, instead of crashing."""
    for law_cls, params in CASES.values():
        law = law_cls(params, H, fast=fast)
        with pytest.raises(ValueError, match=f"13 inputs given for the {N_INPUTS}"):
            law.evaluate([0.0] * 13)


def test_laws_run_the_compiled_kernels_where_they_load():
    for law_cls, params in CASES.values():
        assert law_cls(params, H).fast is load(kernels)


def test_past_parts_of_both_forms_agree(fast):
    """gl_push (one pass, an accumulator per channel) against gl_push_numpy (np.dot per run of equal orders)."""
    rng = np.random.default_rng(11)
    for orders, n in (((0.01, 0.01, -0.01, -0.01), 1000), ((0.3, 0.6, -0.5, -0.8), 1000), ((0.5,), 64),
                      ((0.2, 0.2, 0.2, 0.2, -0.4, 0.7), 300), ((0.4, -0.3), 2)):
        c0, (w, buf) = gl_storage(orders, H, n, compiled=True)
        _, runs = gl_storage(orders, H, n, compiled=False)
        past_c = np.zeros(len(orders))
        past_n = [0.0] * len(orders)
        pos_c = pos_n = 0
        for k in range(2 * n + 5):
            f = rng.normal(size=len(orders)) * (1.0 + k % 5)
            pos_c = fast.gl_push(w, buf, pos_c, f, past_c)
            pos_n = kernels.gl_push_numpy(runs, pos_n, f.tolist(), past_n)
            assert pos_c == pos_n
            scale = np.abs(w * buf[pos_c:pos_c + n - 1]).sum(axis=0)  # sum of |w_j f_j| per channel
            assert np.all(np.abs(past_c - past_n) <= 4.0 * np.sqrt(n) * U * scale), (orders, k)
        assert np.array_equal(np.hstack([b for _, _, _, b in runs]), buf)


def test_the_operator_pushes_alike_in_both_forms(fast):
    rng = np.random.default_rng(12)
    python = GrunwaldLetnikov((0.01, -0.3, 0.5), H, 200, fast=kernels)
    compiled = GrunwaldLetnikov((0.01, -0.3, 0.5), H, 200, fast=fast)
    for _ in range(500):
        f = rng.normal(size=3).tolist()
        for c in range(3):
            assert compiled.value(c, f[c]) == pytest.approx(python.value(c, f[c]), rel=1e-13, abs=1e-13)
        python.push(f)
        compiled.push(f)
    assert compiled.count == python.count == 500
