"""PythonFMU wrapper of the plant: FMI 2.0 co-simulation FMU ``CablePlant``.

Its variables, the exchange rule and the FMU state are :mod:`plant_fmu.plant_block`'s.
"""
from __future__ import annotations

from typing import Any

from pythonfmu import Fmi2Slave

from fmu_support.slave import BlockMethods
from plant_fmu.plant_block import PlantBlock


class CablePlant(BlockMethods, Fmi2Slave):

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.block = PlantBlock(self)
