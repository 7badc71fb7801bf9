r"""Virtual sensor: tip deflection from the force and moment at the needle base.

Lehmann et al. (Lehmann et al.) §II. A force/torque sensor at the needle base
measures the lateral force F_R and the moment M_R at its origin A. A load
model says where the tissue pushes on the inserted part of the needle; its
two unknown load magnitudes follow from the force and moment balances at A,
and the tip deflection from the Euler–Bernoulli cantilever under those loads.

Geometry and sign convention
----------------------------
``z`` runs along the unbent needle from the base (clamp, z = 0) to the tip
(z = L). The sensor origin A sits a distance ``c`` behind the base (z = −c),
so a load at z has lever arm z + c about A. The tip is ``l_in`` below the
tissue surface, so the surface is at l_out = L − l_in. The deflection axis y
points the way the needle bends, i.e. along the load F_2 (the cutting-induced
tip load, or the tissue reaction above the needle in model 1); F_1 is the
tissue reaction below the needle, pushing against the bending. F_1, F_2 are
signed magnitudes: positive in *their own* directions (F_1 along −y, F_2
along +y). The measured quantities are defined by the paper's balances
(1)–(2) at A:

.. math:: F_R = F_1 - F_2, \qquad M_R = F_1\,(l_1 + c) - F_2\,(l_2 + c),

so F_R > 0 is a net lateral load against the bending and M_R > 0 the moment
about A that such a load produces. The tip deflection δ is positive along +y.
A sensor mounted the other way round gives the opposite signs; negate its
columns (the CLI's ``--flip-force`` / ``--flip-moment``).

The three load models (Lehmann et al. §II-A to §II-C)
------------------------------------------------
With ``w`` the distance from the tip and ``s = l_in`` the inserted length:

========  =======================================  ==========================================
model     F_1 (against the bending)                F_2 (along the bending)
========  =======================================  ==========================================
1         triangular, peak at the entry, at l_in/3  triangular, peak at the tip, at 2·l_in/3
2         triangular, peak at the entry, at l_in/3  point load at the tip
3         uniform over l_in, at l_in/2              point load at the tip
========  =======================================  ==========================================

where "at a·l_in" means l_i = l_out + a·l_in (eqs. 3–4) is the load's
centroid measured from the base.

Loads from the balances, and the paper's eqs. (5)–(6)
-----------------------------------------------------
Solving (1)–(2) for the two magnitudes gives

.. math:: F_1 = \frac{M_R - F_R\,(l_2 + c)}{l_1 - l_2}, \qquad F_2 = F_1 - F_R .

The paper prints (5) :math:`F_{1,t} = (F_R(l_2+c) - M_R)/(l_1 - l_2)` and (6)
:math:`F_{2,t} = -F_R - F_{1,t}`. Read with the meaning of (1)–(2) they do not
satisfy (2): substituting gives F_1 − F_2 = 2F_1 + F_R ≠ F_R. They are the
loads written as components along +y (f_1 = −F_1, f_2 = +F_2), which is also
the reading under which the paper's (10), δ = δ_1 + δ_2, adds the two
deflections. With the magnitudes of (1)–(2), as here, the deflection of F_1
enters with a minus sign: δ = δ_2 − δ_1. Both readings give the same
physical answer; this module uses the magnitudes throughout and the tests
check the balances directly.

Deflection: point-load substitution (the paper) and exact distributed loads
---------------------------------------------------------------------------
The paper replaces each distributed load by a point load at its centroid and
uses the cantilever formula δ = F·l²(3L − l)/(6EI) (eqs. 8, 9, 11, 13); the
tip load gives F·L³/(3EI) (eq. 11); superposition gives eqs. (10), (12), (14).

With ``exact_loads=True`` the deflection is that of the distributed loads
themselves. Integrating the tip deflection of a unit point load,
g(z) = z²(3L − z)/(6EI), against the load density (Maxwell–Betti; the same as
solving EI·v'''' = q with v(0) = v'(0) = v''(L) = v'''(L) = 0), and writing
z = L − w, g = (2L³ − 3L²w + w³)/(6EI), a load of total F whose density has
moments E[w] and E[w³] over the inserted length gives

.. math:: \delta = \frac{F\,(2L^3 - 3L^2\,E[w] + E[w^3])}{6EI}.

For a load spread over the inserted length s:

======================  ==========  ===========  ===========================================
density                 E[w]        E[w³]        δ·6EI/F
======================  ==========  ===========  ===========================================
triangular, peak entry  2s/3        2s³/5        2L³ − 2L²s + (2/5)s³
triangular, peak tip    s/3         s³/10        2L³ − L²s + (1/10)s³
uniform                 s/2         s³/4         2L³ − (3/2)L²s + (1/4)s³
======================  ==========  ===========  ===========================================

(s = L recovers the textbook cantilever results FL³/15EI, 11FL³/60EI and
qL⁴/8EI.) A point load at the centroid gives E[w]³ in place of E[w³], so the
substitution misses F·(E[w³] − E[w]³)/(6EI) ≥ 0 per load: 14/135, 17/270 and
1/8 of F·s³/(6EI) for the three densities. The loads themselves are the same
in both variants, because a distributed load and a point load at its centroid
have the same force and moment at A.

Singular and pre-contact samples
--------------------------------
The balances are singular at l_in → 0: l_1 − l_2 = −(a_2 − a_1)·l_in. The
deflection is not: substituting the loads, the 1/l_in cancels against the
difference of the two influence coefficients, and

.. math:: \delta = \frac{-F_R\,(2L^3 - 3L^2 E_2[w] + E_2[w^3])
          + (F_R(l_2 + c) - M_R)\,(3L^2 - \kappa\, s^2)}{6EI},

with κ = (β_1 − β_2)/(a_2 − a_1) (β_i = E_i[w³]/s³) a constant of the model.
This form has no division; it is used for every sample with l_in > 0 and is
algebraically the same as eqs. (8)–(14) with the loads substituted. Its limit
at l_in → 0⁺ is the deflection of a tip force −F_R and tip couple.

* ``l_in <= 0`` (the tip has not reached the tissue): no tissue load acts, the
  needle is free and unloaded, the loads and the deflection are reported as
  0 and the sample is flagged :data:`FLAG_NOT_INSERTED`. Whatever the sensor
  reads there is bias; :func:`needlebend.sensing.recordings.remove_tare` estimates it
  from exactly these samples.
* ``0 < l_in < min_inserted_length``: the deflection is still computed exactly
  (above), but the two loads, which grow like 1/l_in and amplify sensor noise
  without bound, are computed with the denominator l_in floored at
  ``min_inserted_length``; the sample is flagged :data:`FLAG_ILL_CONDITIONED`
  and its loads are bounded estimates, not to be trusted.
* ``l_in > L`` is impossible and raises :class:`ValueError`.

Everything is vectorised over samples (numpy); SI units throughout.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._checks import check_in_range, check_positive

__all__ = [
    "MAX_SENSOR_OFFSET",
    "FLAG_ILL_CONDITIONED",
    "FLAG_NOT_INSERTED",
    "LOAD_SHAPES",
    "MODELS",
    "LoadModel",
    "TissueLoads",
    "VirtualSensorResult",
    "base_reaction",
    "distributed_load_tip_deflection",
    "estimate_tip_deflection",
    "load_tip_deflection",
    "point_load_tip_deflection",
    "tissue_loads",
]

#: Largest sensor offset c accepted, m: the sensor origin sits on the needle holder, within a metre of the base.
MAX_SENSOR_OFFSET = 1.0

#: Flag bit: the tip is not in tissue (l_in <= 0); loads and deflection are 0.
FLAG_NOT_INSERTED = 1
#: Flag bit: 0 < l_in < min_inserted_length; the loads are bounded estimates.
FLAG_ILL_CONDITIONED = 2

#: Load densities over the inserted length: (E[w]/s, E[w³]/s³), with w the
#: distance from the tip and s the inserted length (see the module docstring).
LOAD_SHAPES: dict[str, tuple[float, float]] = {
    "triangular-entry": (2.0 / 3.0, 2.0 / 5.0),
    "triangular-tip": (1.0 / 3.0, 1.0 / 10.0),
    "uniform": (1.0 / 2.0, 1.0 / 4.0),
    "point-tip": (0.0, 0.0),
}


@dataclass(frozen=True)
class LoadModel:
    """One of the paper's needle–tissue load models (Lehmann et al. §II).

    Attributes
    ----------
    number : int
        1, 2 or 3, as in the paper.
    name : str
        Short description.
    shape_1, shape_2 : str
        Densities of F_1 (against the bending) and F_2 (along it), keys of
        :data:`LOAD_SHAPES`.
    """

    number: int
    name: str
    shape_1: str
    shape_2: str

    @property
    def centroid_1(self) -> float:
        """a: F_1 acts at l_1 = l_out + a·l_in (eq. 3)."""
        return 1.0 - LOAD_SHAPES[self.shape_1][0]

    @property
    def centroid_2(self) -> float:
        """b: F_2 acts at l_2 = l_out + b·l_in (eq. 4)."""
        return 1.0 - LOAD_SHAPES[self.shape_2][0]


#: The paper's three models, by number.
MODELS: dict[int, LoadModel] = {
    1: LoadModel(1, "two triangular loads (at l_in/3 and 2 l_in/3)", "triangular-entry", "triangular-tip"),
    2: LoadModel(2, "triangular load at l_in/3 and tip load", "triangular-entry", "point-tip"),
    3: LoadModel(3, "uniform load at l_in/2 and tip load", "uniform", "point-tip"),
}


class _Flagged:
    flags: np.ndarray

    @property
    def not_inserted(self) -> np.ndarray:
        """Boolean mask of samples with the tip outside the tissue."""
        return (self.flags & FLAG_NOT_INSERTED) != 0

    @property
    def ill_conditioned(self) -> np.ndarray:
        """Boolean mask of samples whose loads are floored estimates."""
        return (self.flags & FLAG_ILL_CONDITIONED) != 0


@dataclass(frozen=True, eq=False)
class TissueLoads(_Flagged):
    """Tissue loads of a load model, per sample (Lehmann et al. eqs. 1–4).

    Attributes
    ----------
    model : int
        Load model number.
    inserted_length : ndarray
        l_in, m, as given (may be <= 0 before contact).
    load_1 : ndarray
        F_1, N, positive against the bending (tissue below the needle).
    load_2 : ndarray
        F_2, N, positive along the bending (tip load, or tissue above).
    position_1, position_2 : ndarray
        l_1, l_2: where the point loads act, m from the needle base (eqs. 3–4);
        L for samples not in tissue.
    flags : ndarray of uint8
        Bit set of :data:`FLAG_NOT_INSERTED` and :data:`FLAG_ILL_CONDITIONED`.
    """

    model: int
    inserted_length: np.ndarray
    load_1: np.ndarray
    load_2: np.ndarray
    position_1: np.ndarray
    position_2: np.ndarray
    flags: np.ndarray


@dataclass(frozen=True, eq=False)
class VirtualSensorResult(_Flagged):
    """Tissue loads and tip deflection per sample (Lehmann et al. eqs. 1–14).

    Attributes
    ----------
    model : int
        Load model number.
    exact_loads : bool
        True if the deflection is that of the distributed loads, False for
        the paper's point-load substitution.
    inserted_length : ndarray
        l_in, m, as given.
    load_1, load_2 : ndarray
        F_1 (against the bending) and F_2 (along it), N; 0 before contact.
    position_1, position_2 : ndarray
        l_1, l_2, m from the needle base (eqs. 3–4).
    tip_deflection : ndarray
        δ_tip, m, positive along the bending (eqs. 10, 12, 14, or the exact
        distributed-load deflection); 0 before contact.
    flags : ndarray of uint8
        Bit set of :data:`FLAG_NOT_INSERTED` and :data:`FLAG_ILL_CONDITIONED`.
    """

    model: int
    exact_loads: bool
    inserted_length: np.ndarray
    load_1: np.ndarray
    load_2: np.ndarray
    position_1: np.ndarray
    position_2: np.ndarray
    tip_deflection: np.ndarray
    flags: np.ndarray


# ---------------------------------------------------------------------- closed forms
def point_load_tip_deflection(force, position, length: float, flexural_rigidity: float):
    """Tip deflection of a cantilever under a point load (Lehmann et al. eqs. 8, 9, 11, 13).

    .. math:: \\delta = F\\,a^2 (3L - a) / (6EI)

    Parameters
    ----------
    force : float or array_like
        Load F, N, along the deflection.
    position : float or array_like
        Distance a of the load from the clamp, m, in [0, L].
    length : float
        Cantilever length L, m.
    flexural_rigidity : float
        EI, N·m².

    Returns
    -------
    float or ndarray
        Tip deflection, m.
    """
    L = check_positive("length", length, "m")
    ei = check_positive("flexural_rigidity", flexural_rigidity, "N·m²")
    a = np.asarray(position, dtype=float)
    _within("position", a, 0.0, L)
    return np.asarray(force, dtype=float) * a**2 * (3.0 * L - a) / (6.0 * ei)


def distributed_load_tip_deflection(total, inserted_length, length: float, flexural_rigidity: float, shape: str):
    """Exact tip deflection of a distributed load over the distal ``inserted_length``.

    Solves EI·v'''' = q on a cantilever clamped at z = 0 with the load q
    spread over z ∈ [L − s, L] (s = inserted_length) in closed form:
    δ = F·(2L³ − 3L²E[w] + E[w³])/(6EI), w the distance from the tip (see the
    module docstring for the table of moments). With s = L this is FL³/15EI
    (triangular, peak at the clamp), 11FL³/60EI (triangular, peak at the tip)
    and qL⁴/8EI (uniform, F = qL).

    Parameters
    ----------
    total : float or array_like
        Total load F = ∫q dz, N, along the deflection.
    inserted_length : float or array_like
        Loaded length s, m, in [0, L]; s = 0 is a point load at the tip.
    length : float
        Cantilever length L, m.
    flexural_rigidity : float
        EI, N·m².
    shape : {"triangular-entry", "triangular-tip", "uniform", "point-tip"}
        Density of the load: peak at the proximal end of the loaded part,
        peak at the tip, uniform, or concentrated at the tip.

    Returns
    -------
    float or ndarray
        Tip deflection, m.
    """
    L = check_positive("length", length, "m")
    ei = check_positive("flexural_rigidity", flexural_rigidity, "N·m²")
    if shape not in LOAD_SHAPES:
        raise ValueError(f"shape must be one of {sorted(LOAD_SHAPES)} (got {shape!r})")
    s = np.asarray(inserted_length, dtype=float)
    _within("inserted_length", s, 0.0, L)
    m1, m3 = LOAD_SHAPES[shape]
    return np.asarray(total, dtype=float) * _influence(L, s, m1, m3) / (6.0 * ei)


def _within(name, arr, lo, hi):
    bad = ~np.isfinite(arr) | (arr < lo) | (arr > hi)
    if bad.any():
        i = int(np.flatnonzero(bad.ravel())[0])
        raise ValueError(f"{name} must be in [{lo:g}, {hi:g}] m, the cantilever (got {arr.ravel()[i]:g} at sample {i})")


def _influence(L, s, m1, m3):
    """6EI × tip deflection per unit load: 2L³ − 3L²·m1·s + m3·s³."""
    return 2.0 * L**3 - 3.0 * L**2 * m1 * s + m3 * s**3


# ---------------------------------------------------------------------- inputs
def _model(model) -> LoadModel:
    if isinstance(model, LoadModel):
        return model
    try:
        key = int(model)
    except (TypeError, ValueError):
        key = None
    if key not in MODELS or isinstance(model, bool) or (isinstance(model, float) and model != key):
        raise ValueError(f"model must be one of 1, 2, 3 (got {model!r})")
    return MODELS[key]


def _finite_array(name: str, values) -> np.ndarray:
    arr = np.asarray(values, dtype=float)
    bad = ~np.isfinite(arr)
    if bad.any():
        i = int(np.flatnonzero(bad.ravel())[0])
        raise ValueError(f"{name} must be finite (got {arr.ravel()[i]} at sample {i})")
    return arr


def _inserted(inserted_length, L: float) -> np.ndarray:
    s = _finite_array("inserted_length", inserted_length)
    over = s > L * (1.0 + 1e-12)
    if over.any():
        i = int(np.flatnonzero(over.ravel())[0])
        raise ValueError(
            f"inserted_length must be <= the needle length {L:g} m (got {s.ravel()[i]:g} m at sample {i})"
        )
    return s


def _common(force, moment, inserted_length, model, needle_length, sensor_offset, min_inserted_length):
    m = _model(model)
    L = check_positive("needle_length", needle_length, "m")
    c = check_in_range("sensor_offset", sensor_offset, 0.0, MAX_SENSOR_OFFSET, "m", closed_low=True)
    s_min = check_positive("min_inserted_length", min_inserted_length, "m")
    f = _finite_array("force", force)
    mo = _finite_array("moment", moment)
    s = _inserted(inserted_length, L)
    try:
        f, mo, s = np.broadcast_arrays(f, mo, s)
    except ValueError:
        raise ValueError(
            f"force, moment and inserted_length must have the same number of samples "
            f"(got shapes {np.shape(f)}, {np.shape(mo)}, {np.shape(s)})"
        ) from None
    return m, L, c, s_min, f, mo, s


# ---------------------------------------------------------------------- the method
def tissue_loads(
    force,
    moment,
    inserted_length,
    *,
    model,
    needle_length: float,
    sensor_offset: float = 0.0,
    min_inserted_length: float = 1e-3,
) -> TissueLoads:
    """Tissue loads F_1, F_2 from the measured F_R, M_R (Lehmann et al. eqs. 1–4).

    Solves the balances (1)–(2) — not the paper's eqs. (5)–(6), which are
    the same loads written along +y (see the module docstring).

    Parameters
    ----------
    force : array_like
        F_R, N, lateral force at the sensor origin A (convention of eq. 2).
    moment : array_like
        M_R, N·m, moment at A (convention of eq. 1).
    inserted_length : array_like
        l_in, m; <= 0 while the tip is outside the tissue; must be <= L.
    model : {1, 2, 3} or LoadModel
        Load model of Lehmann et al. §II-A, §II-B, §II-C.
    needle_length : float
        L, m.
    sensor_offset : float, optional
        c, m, distance from the needle base back to the sensor origin A.
    min_inserted_length : float, optional
        Below this l_in (m, > 0) the load denominators are floored and the
        sample is flagged :data:`FLAG_ILL_CONDITIONED`.

    Returns
    -------
    TissueLoads
    """
    m, L, c, s_min, f, mo, s = _common(
        force, moment, inserted_length, model, needle_length, sensor_offset, min_inserted_length
    )
    return _loads(m, L, c, s_min, f, mo, s)


def _loads(m: LoadModel, L, c, s_min, f, mo, s) -> TissueLoads:
    a1, a2 = m.centroid_1, m.centroid_2
    inside = s > 0.0
    s_pos = np.where(inside, s, 0.0)
    l1 = L - (1.0 - a1) * s_pos  # eq. (3): l_out + a·l_in
    l2 = L - (1.0 - a2) * s_pos  # eq. (4): l_out + b·l_in
    denom = (a2 - a1) * np.maximum(s_pos, s_min)  # = l_2 − l_1, floored
    load_1 = np.where(inside, (f * (l2 + c) - mo) / denom, 0.0)
    load_2 = np.where(inside, load_1 - f, 0.0)
    flags = np.where(inside, np.where(s < s_min, FLAG_ILL_CONDITIONED, 0), FLAG_NOT_INSERTED).astype(np.uint8)
    return TissueLoads(m.number, s, load_1, load_2, l1, l2, flags)


def estimate_tip_deflection(
    force,
    moment,
    inserted_length,
    *,
    model,
    needle_length: float,
    flexural_rigidity: float,
    sensor_offset: float = 0.0,
    exact_loads: bool = False,
    min_inserted_length: float = 1e-3,
) -> VirtualSensorResult:
    """The virtual sensor: tissue loads and tip deflection per sample (Lehmann et al. §II).

    Parameters
    ----------
    force : array_like
        F_R, N, lateral force at the sensor origin A (convention of eq. 2:
        F_R = F_1 − F_2).
    moment : array_like
        M_R, N·m, moment at A (eq. 1: M_R = F_1(l_1 + c) − F_2(l_2 + c)).
    inserted_length : array_like
        l_in, m, the insertion depth of the tip; <= 0 before contact.
    model : {1, 2, 3} or LoadModel
        Load model (Lehmann et al. §II-A, §II-B, §II-C).
    needle_length : float
        L, m.
    flexural_rigidity : float
        EI, N·m² (:attr:`needlebend.Needle.flexural_rigidity`).
    sensor_offset : float, optional
        c, m, from the needle base back to the sensor origin (eqs. 1, 5).
    exact_loads : bool, optional
        False: the paper's point loads at the centroids (eqs. 8–14). True: the
        exact Euler–Bernoulli deflection of the distributed loads.
    min_inserted_length : float, optional
        Threshold, m, below which the loads are flagged ill-conditioned.

    Returns
    -------
    VirtualSensorResult
        Arrays of the broadcast shape of the inputs.

    Notes
    -----
    The deflection is evaluated in the division-free form of the module
    docstring, which equals δ = F_2·G_2 − F_1·G_1 (eqs. 10, 12, 14 with the
    loads of (1)–(2)) for l_in > 0 and stays finite as l_in → 0.
    """
    m, L, c, s_min, f, mo, s = _common(
        force, moment, inserted_length, model, needle_length, sensor_offset, min_inserted_length
    )
    ei = check_positive("flexural_rigidity", flexural_rigidity, "N·m²")
    loads = _loads(m, L, c, s_min, f, mo, s)
    (w1, b1), (w2, b2) = _moments(m, exact_loads)
    sp = np.where(s > 0.0, s, 0.0)
    kappa = (b1 - b2) / (w1 - w2)
    g2 = _influence(L, sp, w2, b2)
    defl = (-f * g2 + (f * (loads.position_2 + c) - mo) * (3.0 * L**2 - kappa * sp**2)) / (6.0 * ei)
    defl = np.where(s > 0.0, defl, 0.0)
    return VirtualSensorResult(
        model=loads.model,
        exact_loads=bool(exact_loads),
        inserted_length=loads.inserted_length,
        load_1=loads.load_1,
        load_2=loads.load_2,
        position_1=loads.position_1,
        position_2=loads.position_2,
        tip_deflection=defl,
        flags=loads.flags,
    )


def _moments(m: LoadModel, exact: bool):
    """((E[w]/s, E[w³]/s³) of F_1, of F_2); point loads use E[w]³ for E[w³]."""
    out = []
    for shape in (m.shape_1, m.shape_2):
        w, w3 = LOAD_SHAPES[shape]
        out.append((w, w3 if exact else w**3))
    return out


def _forward_inputs(model, load_1, load_2, inserted_length, needle_length):
    """The checked inputs of a forward-model call: (LoadModel, L, F_1, F_2, l_in)."""
    m = _model(model)
    L = check_positive("needle_length", needle_length, "m")
    f1 = _finite_array("load_1", load_1)
    f2 = _finite_array("load_2", load_2)
    s = _inserted(inserted_length, L)
    _within("inserted_length", s, 0.0, L)
    return m, L, f1, f2, s


def load_tip_deflection(
    load_1,
    load_2,
    inserted_length,
    *,
    model,
    needle_length: float,
    flexural_rigidity: float,
    exact_loads: bool = False,
):
    """Tip deflection of given tissue loads (Lehmann et al. eqs. 8–14), the forward model.

    δ = F_2·G_2 − F_1·G_1 with the influence coefficients G of the point
    loads at l_1, l_2 (eqs. 8, 9, 11, 13) or of the distributed loads.

    Parameters
    ----------
    load_1, load_2 : array_like
        F_1 (against the bending) and F_2 (along it), N.
    inserted_length : array_like
        l_in, m, in [0, L].
    model : {1, 2, 3} or LoadModel
    needle_length : float
        L, m.
    flexural_rigidity : float
        EI, N·m².
    exact_loads : bool, optional
        Distributed loads instead of the paper's point loads.

    Returns
    -------
    ndarray
        Tip deflection, m.
    """
    m, L, f1, f2, s = _forward_inputs(model, load_1, load_2, inserted_length, needle_length)
    ei = check_positive("flexural_rigidity", flexural_rigidity, "N·m²")
    (w1, b1), (w2, b2) = _moments(m, exact_loads)
    return (f2 * _influence(L, s, w2, b2) - f1 * _influence(L, s, w1, b1)) / (6.0 * ei)


def base_reaction(load_1, load_2, inserted_length, *, model, needle_length: float, sensor_offset: float = 0.0):
    """Force and moment at the sensor origin produced by given loads (eqs. 1–2).

    The statics of any load set, point or distributed: a distributed load
    has the force and moment of a point load at its centroid.

    Parameters
    ----------
    load_1, load_2 : array_like
        F_1 (against the bending) and F_2 (along it), N.
    inserted_length : array_like
        l_in, m, in [0, L].
    model : {1, 2, 3} or LoadModel
    needle_length : float
        L, m.
    sensor_offset : float, optional
        c, m.

    Returns
    -------
    (ndarray, ndarray)
        F_R = F_1 − F_2 (N) and M_R = F_1(l_1 + c) − F_2(l_2 + c) (N·m).
    """
    m, L, f1, f2, s = _forward_inputs(model, load_1, load_2, inserted_length, needle_length)
    c = check_in_range("sensor_offset", sensor_offset, 0.0, MAX_SENSOR_OFFSET, "m", closed_low=True)
    l1 = L - (1.0 - m.centroid_1) * s
    l2 = L - (1.0 - m.centroid_2) * s
    return f1 - f2, f1 * (l1 + c) - f2 * (l2 + c)
