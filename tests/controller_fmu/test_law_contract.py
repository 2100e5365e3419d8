"""The ControlLaw contract every law keeps, in both forms of its kernels: truthful feedthrough
declarations (they become the FMUs' ModelStructure), evaluate() without side effects, commit()
only after evaluate()."""
from __future__ import annotations

import pytest

from controller_fmu import kernels
from controller_fmu.base import INPUTS
from controller_fmu.pid import PidLaw
from controller_fmu.pid_fontsm import PidFontsmLaw
from controller_fmu.pid_nftsm import PidNftsmLaw
from controller_fmu.tde_smc import TdeSmcLaw

# small alternating inputs, scaled per law so no output saturates (TDE-SMC's sat() is flat outside phi)
LAWS = [(PidFontsmLaw, 0.01), (PidNftsmLaw, 0.01), (PidLaw, 0.01), (TdeSmcLaw, 0.001)]


@pytest.fixture(params=["python", "compiled"])
def fast_form(request):
    return kernels if request.param == "python" else request.getfixturevalue("fast")


@pytest.mark.parametrize("law_cls, scale", LAWS, ids=lambda v: getattr(v, "name", str(v)))
@pytest.mark.parametrize("warmup", [0, 3])
def test_feedthrough_is_truthful(law_cls, scale, warmup, fast_form):
    """Perturbing input b of joint j changes exactly the outputs of joint j that declare b (at k = 0 and later)."""
    ft = law_cls.feedthrough()
    bases = [o[0] for o in law_cls.OUTPUTS]
    assert set(ft) == set(bases) and bases[0] == "tau"
    x = [scale * (k + 1) * (-1) ** k for k in range(14)]
    law = law_cls(fast=fast_form)
    for _ in range(warmup):
        law.evaluate([0.5 * v for v in x])
        law.commit()
    ref = law.evaluate(x)
    for bi, (b, _, _) in enumerate(INPUTS):
        for j in (0, 1):
            y = list(x)
            y[2 * bi + j] += 1e-3
            got = law.evaluate(y)
            for oi, o in enumerate(bases):
                for i in (0, 1):
                    changed = got[2 * oi + i] != ref[2 * oi + i]
                    assert changed == (i == j and b in ft[o]), (o, i, b, j)


@pytest.mark.parametrize("law_cls, scale", LAWS, ids=lambda v: getattr(v, "name", str(v)))
def test_commit_requires_evaluate(law_cls, scale, fast_form):
    law = law_cls(fast=fast_form)
    with pytest.raises(RuntimeError):
        law.commit()
    law.evaluate([scale] * 14)
    law.commit()
    with pytest.raises(RuntimeError):  # once per evaluated sample
        law.commit()
