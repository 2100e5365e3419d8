"""PythonFMU3 wrapper of the plant: FMI 3.0 co-simulation FMU ``CablePlant``.

Its variables, the exchange rule and the FMU state are :mod:`plant_fmu.plant_block`'s.
"""
from __future__ import annotations

from typing import Any

from pythonfmu3 import Fmi3Slave

from fmu_support.slave3 import BlockMethods3
from plant_fmu.plant_block import PlantBlock


class CablePlant(BlockMethods3, Fmi3Slave):

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.block = PlantBlock(self)
