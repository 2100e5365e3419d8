"""Cable-driven 2-DOF flexible-joint manipulator: FMI-free dynamics (eqs. 1-3, 29-32)."""
from .params import PlantParams
from .dynamics import CablePlant

__all__ = ["PlantParams", "CablePlant"]
