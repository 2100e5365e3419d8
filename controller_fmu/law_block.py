"""The FMI variables of a :class:`controller_fmu.base.ControlLaw`, for the controller FMUs.

Parameters: every field of the law's ``Params`` (flat names, ``K_p[1]`` ...) and
``sample_period``; inputs: :data:`controller_fmu.base.INPUTS`; outputs: the law's
``OUTPUTS``, each depending directly on the inputs of its own joint that
``feedthrough()`` names; an output that is pure state (``k_hat``) declares every input of
its joint, because setting one moves it to the next sample. The exchange rule is
:class:`fmu_support.sampled.SampledBlock`'s; the FMU state is the law's (``get_state``). The FMI 2.0
wrapper of a law (``pid_fmu.py``) and its FMI 3.0 one (``pid_fmu3.py``) both create this block.
"""
from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from fmu_support.block import Slave
from fmu_support.paramspec import replace_flat
from fmu_support.sampled import SampledBlock

from .base import INPUTS, ControlLaw


class LawBlock(SampledBlock):
    """The helper object of a controller FMU: ``self.block = LawBlock(self, PidLaw)``."""

    OWNER = "controller"

    def __init__(self, slave: Slave, law_cls: type[ControlLaw]) -> None:
        title = law_cls.__doc__.strip().splitlines()[0] if law_cls.__doc__ else law_cls.name
        super().__init__(slave, description=title.split("; see ")[0])
        self.law_cls = law_cls
        self.defaults = law_cls.Params()
        self.params = self.add_parameters(self.defaults)
        self.add_sample_period(
            "sample period h of the discrete control law; a communication step is h or n h (n samples), or "
            "shorter at the end of a run; allowed: > 0")
        self.add_inputs(INPUTS)
        feed = law_cls.feedthrough()
        every = tuple(b for b, _, _ in INPUTS)
        self.add_outputs(law_cls.OUTPUTS, lambda base, i: [f"{b}[{i}]" for b in feed[base] or every])
        self.reset()

    def build(self) -> None:
        self.law = self.law_cls(replace_flat(self.defaults, self.params, "controller"),
                                self.parameters["sample_period"])

    def outputs(self) -> Sequence[float]:
        return self.law.evaluate(self.x)

    def commit(self) -> None:
        self.law.commit()

    def model_state(self) -> dict[str, Any]:
        return self.law.get_state()

    def set_model_state(self, state: dict[str, Any]) -> None:
        self.build()
        self.law.set_state(state)
