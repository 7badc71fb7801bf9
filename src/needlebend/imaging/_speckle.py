"""Helpers the image generators share: decibels and unit complex speckle (see :mod:`needlebend.imaging.synthetic`)."""

from __future__ import annotations

import math

import numpy as np
from scipy import ndimage as ndi

__all__: list[str] = []


def _db(x: float) -> float:
    return 10.0 ** (x / 20.0)


def _speckle_unit(shape, rng) -> np.ndarray:
    """Complex white scatterers (unit variance), complex64."""
    parts = rng.standard_normal((2, *shape), dtype=np.float32)  # the real parts, then the imaginary parts
    parts *= np.float32(1.0 / math.sqrt(2.0))
    w = np.empty(shape, dtype=np.complex64)
    w.real = parts[0]
    w.imag = parts[1]
    return w


def _speckle_rms(sigma_px) -> float:
    """RMS of ``G * w`` for unit-variance white ``w``: sqrt(sum g^2)."""
    n = int(math.ceil(5 * max(sigma_px))) * 2 + 1
    d = np.zeros((n, n))
    d[n // 2, n // 2] = 1.0
    g = ndi.gaussian_filter(d, sigma_px, mode="constant")
    return float(np.sqrt(np.sum(g * g)))
