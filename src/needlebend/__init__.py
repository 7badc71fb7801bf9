"""needlebend: where a flexible needle's tip is, and where it is going.

SI units throughout (m, N, Pa, rad, N·m/rad).
"""

from .model.identification import Identification, identify, reachable_deflection
from .model.lumped import LumpedModel, Shape, radius_of_curvature
from .model.needle import Needle
from .model.nonholonomic import NonholonomicModel
from .model.path_fit import identify_path
from .model.path_memory import PathMemoryModel
from .model.planning import Plan, plan

__all__ = [
    "Needle",
    "LumpedModel",
    "Shape",
    "radius_of_curvature",
    "identify",
    "Identification",
    "reachable_deflection",
    "PathMemoryModel",
    "NonholonomicModel",
    "identify_path",
    "plan",
    "Plan",
]
__version__ = "0.1.0"
