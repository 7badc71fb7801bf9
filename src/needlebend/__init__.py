"""needlebend: where a flexible needle's tip is, and where it is going.

SI units throughout (m, N, Pa, rad, N·m/rad).
"""

from .model.identification import Identification, identify, reachable_deflection
from .model.lumped import LumpedModel, Shape, radius_of_curvature
from .model.needle import Needle

__all__ = [
    "Needle",
    "LumpedModel",
    "Shape",
    "radius_of_curvature",
    "identify",
    "Identification",
    "reachable_deflection",
]
__version__ = "0.1.0"
