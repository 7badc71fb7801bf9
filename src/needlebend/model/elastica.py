r"""Continuous (Euler–Bernoulli elastica) cantilevers: the oracles of the lumped model.

These solve the inextensible elastica EI(σ)·dΘ/dσ = M(σ) by adaptive ODE
integration (:func:`scipy.optimize` / :func:`scipy.integrate.solve_ivp` at
rtol 1e-12), with nothing shared with the lumped code. σ is arc length from the
tip; Θ the tangent angle; loads act along +lateral. SI units.

``dead_load_cantilever``
    Clamped at σ = L, tip load P of fixed direction normal to the clamp axis
    (a hung mass): M(σ) = P·x(σ), x the axial lever arm. The tip angle is found
    by shooting. Known values: for PL²/EI = 1, 2, 10 the tip deflection is
    v/L = 0.30172, 0.49346, 0.81061 (Bisshopp & Drucker 1945).
``follower_load_cantilever``
    Tip load Q normal to the tip tangent (Rossa et al., eq. 10). In the tip's frame
    the problem is an initial-value problem: dψ/dσ = M/EI(σ),
    dM/dσ = Q cos ψ, ψ(0) = M(0) = 0, with ψ the angle relative to the tip.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from scipy import integrate, optimize

__all__ = ["dead_load_cantilever", "follower_load_cantilever", "small_deflection"]

_RTOL = 1e-12
_ATOL = 1e-15


def small_deflection(load: float, length: float, flexural_rigidity: float) -> float:
    """Linear tip deflection P·L³/(3EI) of a cantilever, m."""
    return load * length**3 / (3.0 * flexural_rigidity)


def dead_load_cantilever(load: float, length: float, flexural_rigidity: float) -> tuple[float, float, float]:
    """Large-deflection cantilever under a tip load of fixed direction.

    Parameters
    ----------
    load : float
        Tip load P, N, normal to the unbent beam; the shooting is reliable up
        to |P|·L²/EI = 100 (beyond, the tip angle is within 1e-3 rad of π/2).
    length : float
        Beam length L, m.
    flexural_rigidity : float
        EI, N·m².

    Returns
    -------
    tip_deflection : float
        Lateral tip displacement, m.
    tip_axial : float
        Axial tip position from the clamp, m.
    tip_angle : float
        Tip slope, rad.
    """
    if load == 0.0:
        return 0.0, length, 0.0
    p_over_ei = load / flexural_rigidity

    def rhs(_s, y):
        theta, x, _v = y  # going from the tip to the clamp
        return [-p_over_ei * x, math.cos(theta), math.sin(theta)]

    def clamp_angle(alpha):
        sol = integrate.solve_ivp(rhs, (0.0, length), [alpha, 0.0, 0.0], rtol=_RTOL, atol=_ATOL, method="DOP853")
        return sol.y[0, -1], sol

    # the physical tip angle is the root nearest to ±π/2 (for large loads the shooting
    # function has further roots where the beam would loop): scan down from there
    grid = math.copysign(1.0, load) * np.linspace(math.pi / 2, 0.0, 33)
    values = [clamp_angle(a)[0] for a in grid]
    j = next(i for i in range(1, len(grid)) if values[i] == 0.0 or (values[i] > 0) != (values[0] > 0))
    alpha = optimize.brentq(lambda a: clamp_angle(a)[0], grid[j], grid[j - 1], xtol=1e-15)
    _, sol = clamp_angle(alpha)
    return float(sol.y[2, -1]), float(sol.y[1, -1]), float(alpha)


def follower_load_cantilever(
    load: float,
    length: float,
    flexural_rigidity: float | Callable[[np.ndarray], np.ndarray],
) -> tuple[float, float, float]:
    """Large-deflection cantilever under a follower tip load.

    Parameters
    ----------
    load : float
        Tip load Q, N, normal to the tip tangent.
    length : float
        Flexible length (the insertion depth), m; clamped at its proximal end.
    flexural_rigidity : float or callable
        EI in N·m², or a function of the arc length from the tip σ (m)
        returning the bending rigidity there (a tissue-stiffened needle).

    Returns
    -------
    tip_deflection, tip_axial, tip_angle : float
        Lateral and axial tip position relative to the clamp (m), tip angle (rad).
    """
    rigidity = flexural_rigidity if callable(flexural_rigidity) else (lambda _s, b=flexural_rigidity: b)

    def rhs(s, y):
        psi, moment, x, v = y
        return [moment / rigidity(s), load * math.cos(psi), math.cos(psi), math.sin(psi)]

    sol = integrate.solve_ivp(rhs, (0.0, length), [0.0, 0.0, 0.0, 0.0], rtol=_RTOL, atol=_ATOL, method="DOP853")
    psi_l, _m, x, v = sol.y[:, -1]
    # tip relative to the clamp: rotate the tip-frame sum ∫ e^{-iψ} by the tip angle ψ(L)
    lateral = math.sin(psi_l) * x - math.cos(psi_l) * v
    axial = math.cos(psi_l) * x + math.sin(psi_l) * v
    return float(lateral), float(axial), float(psi_l)
