"""Cable-driven 2-DOF flexible-joint manipulator: FMI-free dynamics (eqs. 1-3, 29-32)."""
from .dynamics import CablePlantModel
from .params import PlantParams

__all__ = ["PlantParams", "CablePlantModel"]
