"""The controllers the master can run: which FMU, which law, which parameter preset."""
from __future__ import annotations

import dataclasses
import importlib
from typing import Any


@dataclasses.dataclass(frozen=True)
class ControllerEntry:
    name: str  # --controller value
    fmu: str  # model identifier, fmus/<fmu>.fmu
    law_path: str  # "module:Class" of the FMI-free law
    label: str  # for plots and tables
    preset: str | None = None  # name in the law module's PRESETS, if any

    @property
    def law(self) -> Any:
        module, cls = self.law_path.split(":")
        return getattr(importlib.import_module(module), cls)

    def default_params(self) -> Any:
        """The parameter set this entry runs with before any --set override."""
        if self.preset is None:
            return self.law.Params()
        module = importlib.import_module(self.law_path.split(":")[0])
        return module.PRESETS[self.preset]


CONTROLLERS: dict[str, ControllerEntry] = {
    e.name: e for e in (
        ControllerEntry("pid_fontsm", "PidFontsm", "controller_fmu.pid_fontsm:PidFontsmLaw",
                        "proposed TDE adaptive PID-FONTSM"),
        ControllerEntry("pid_nftsm", "PidNftsm", "controller_fmu.pid_nftsm:PidNftsmLaw",
                        "Van's TDE adaptive PID-NFTSM"),
        ControllerEntry("pid1", "Pid", "controller_fmu.pid:PidLaw", "PID 1", preset="pid1"),
        ControllerEntry("pid2", "Pid", "controller_fmu.pid:PidLaw", "PID 2", preset="pid2"),
        ControllerEntry("tde_smc", "TdeSmc", "controller_fmu.tde_smc:TdeSmcLaw", "TDE-based SMC"),
    )
}


def get_controller(name: str) -> ControllerEntry:
    try:
        return CONTROLLERS[name]
    except KeyError:
        raise ValueError(f"controller = {name!r} is not allowed: choose one of {', '.join(CONTROLLERS)}") from None
