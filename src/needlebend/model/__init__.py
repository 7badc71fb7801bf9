"""The needle and its model (Rossa et al. §II–IV): the needle's cross-section, the lumped
needle–tissue model, the continuous elastica it is checked against, and identification."""

from .kernel import kernel_name

__all__ = ["kernel_name"]
