"""needlebend: where a flexible needle's tip is, and where it is going.

SI units throughout (m, N, Pa, rad, N·m/rad).

The public names below are imported on first use (PEP 562), so that
``import needlebend`` (and ``needlebend --version``) loads no numerical
library until one is needed.
"""

from __future__ import annotations

import importlib

__version__ = "0.1.0"

#: public name -> the module that defines it
_PUBLIC = {
    "Needle": ".model.needle",
    "PAPER_NEEDLE": ".model.needle",
    "LumpedModel": ".model.lumped",
    "Shape": ".model.lumped",
    "radius_of_curvature": ".model.lumped",
    "identify": ".model.identification",
    "Identification": ".model.identification",
    "reachable_deflection": ".model.identification",
    "PathMemoryModel": ".model.path_memory",
    "NonholonomicModel": ".model.nonholonomic",
    "identify_path": ".model.path_fit",
    "identify_layered_path": ".model.path_fit",
    "plan": ".model.planning",
    "Plan": ".model.planning",
}

__all__ = list(_PUBLIC)


def __getattr__(name: str):
    if name in _PUBLIC:
        value = getattr(importlib.import_module(_PUBLIC[name], __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(__all__))
