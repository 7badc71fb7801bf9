r"""Synthetic recordings with a known truth, for tests and demos.

Force/torque insertions (the virtual sensor)
--------------------------------------------
A needle of length L and rigidity EI is pushed at constant speed v: the tip
starts ``approach`` above the tissue surface, so the inserted length is
l_in(t) = v·t − approach (<= 0 before contact). Once inside, two loads act
over the inserted length s = l_in: a load F_2 along the bending (a tip point
load Q, or a triangular load peaked at the tip) and the tissue reaction F_1
against it, with a density chosen from :data:`DISTRIBUTIONS`:

=================  ===================================  ===================  ==============
distribution       F_1 density (distance w from tip)    F_2                  matching model
=================  ===================================  ===================  ==============
``two-triangular``  triangular, peak at the entry        triangular, peak tip  1
``triangular``      triangular, peak at the entry        tip point load        2
``uniform``         uniform                              tip point load        3
``parabolic``       ∝ w², peak at the entry              tip point load        none
=================  ===================================  ===================  ==============

The magnitudes: F_2 = ``tip_load`` (constant, as Rossa et al. assumes of the
cutting force) and F_1 is whatever makes the tip follow the deflection
profile δ(s) = ``final_deflection``·(s/``final_depth``)^``deflection_exponent``,
i.e. F_1 = (F_2·G_2 − δ)/G_1 with the exact distributed-load influence
coefficients G = (2L³ − 3L²E[w] + E[w³])/(6EI). The base force and moment
follow from statics (Lehmann et al. eqs. 1–2, the distributed load acting through
its centroid); Gaussian sensor noise and a constant bias are added. So the
true deflection is exact for the chosen distribution, and the virtual
sensor's exact-load variant of the matching model must recover it to within
the noise.

Axial-force insertions through a thin sample (tip-load identification)
-----------------------------------------------------------------------
Rossa et al. §V-C, Fig. 10: the axial force is 0 before contact, then
P·min(1, d/d_p) + b·d while the tip cuts (d_p a puncture ramp), falls
linearly to the friction plateau b·d_1 while the bevel of length ℓ_b passes
the exit surface, and stays at b·d_1 afterwards.

SI units throughout.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .._checks import check_nonnegative, check_positive
from ..model.needle import PAPER_NEEDLE
from .recordings import AxialForceRecording, ForceTorqueRecording, write_csv

__all__ = [
    "DISTRIBUTIONS",
    "PAPER_NEEDLE",
    "SyntheticRecording",
    "synthetic_axial_recording",
    "synthetic_recording",
]

# PAPER_NEEDLE (re-exported): the papers' 18 G needle, defined once in needlebend.model.needle.

# (E[w]/s, E[w³]/s³) of the densities used here, w the distance from the tip
_MOMENTS = {
    "triangular-entry": (2.0 / 3.0, 2.0 / 5.0),
    "triangular-tip": (1.0 / 3.0, 1.0 / 10.0),
    "uniform": (1.0 / 2.0, 1.0 / 4.0),
    "parabolic-entry": (3.0 / 4.0, 1.0 / 2.0),
    "point-tip": (0.0, 0.0),
}

#: distribution → (density of F_1, density of F_2).
DISTRIBUTIONS: dict[str, tuple[str, str]] = {
    "two-triangular": ("triangular-entry", "triangular-tip"),
    "triangular": ("triangular-entry", "point-tip"),
    "uniform": ("uniform", "point-tip"),
    "parabolic": ("parabolic-entry", "point-tip"),
}


@dataclass(frozen=True, eq=False)
class SyntheticRecording:
    """A synthetic force/torque insertion and its truth, SI units.

    Attributes
    ----------
    time, depth : ndarray
        s; inserted length l_in, m.
    force, moment : ndarray
        Measured F_R (N) and M_R (N·m): truth + bias + noise.
    true_force, true_moment : ndarray
        Noise- and bias-free F_R, M_R.
    true_deflection : ndarray
        Tip deflection, m, positive along the bending.
    load_1, load_2 : ndarray
        True F_1 (against the bending) and F_2 (along it), N; 0 before contact.
    distribution : str
    needle_length, flexural_rigidity, sensor_offset : float
        L (m), EI (N·m²), c (m).
    """

    time: np.ndarray
    depth: np.ndarray
    force: np.ndarray
    moment: np.ndarray
    true_force: np.ndarray
    true_moment: np.ndarray
    true_deflection: np.ndarray
    load_1: np.ndarray
    load_2: np.ndarray
    distribution: str
    needle_length: float
    flexural_rigidity: float
    sensor_offset: float

    def as_recording(self) -> ForceTorqueRecording:
        """The measured part as a :class:`~needlebend.sensing.recordings.ForceTorqueRecording`."""
        rows = np.arange(2, self.time.size + 2, dtype=np.int64)
        return ForceTorqueRecording(self.time, self.depth, self.force, self.moment, rows, {}, "synthetic")

    def to_csv(self, path, *, with_truth: bool = True):
        """Write the documented layout (``time_s, depth_mm, force_y_n, moment_x_nm``).

        With ``with_truth`` a further column ``true_deflection_mm`` is added
        (readers keep it in ``extra``).
        """
        cols = {
            "time_s": self.time,
            "depth_mm": self.depth * 1e3,
            "force_y_n": self.force,
            "moment_x_nm": self.moment,
        }
        if with_truth:
            cols["true_deflection_mm"] = self.true_deflection * 1e3
        return write_csv(path, cols, fmt="%.10g")


def synthetic_recording(
    *,
    distribution: str = "uniform",
    needle_length: float = PAPER_NEEDLE.length,
    flexural_rigidity: float = PAPER_NEEDLE.flexural_rigidity,
    sensor_offset: float = 0.0,
    tip_load: float = 0.5,
    final_depth: float = 0.135,
    final_deflection: float = 0.02,
    deflection_exponent: float = 2.0,
    speed: float = 0.02,
    rate: float = 1000.0,
    approach: float = 0.005,
    force_noise: float = 0.005,
    moment_noise: float = 5e-4,
    force_bias: float = 0.0,
    moment_bias: float = 0.0,
    seed: int | None = 0,
) -> SyntheticRecording:
    """A synthetic constant-speed insertion with a known tissue-load distribution.

    Parameters
    ----------
    distribution : {"two-triangular", "triangular", "uniform", "parabolic"}
        Load densities (module docstring).
    needle_length, flexural_rigidity : float
        L (m) and EI (N·m²); default the paper's 18 G needle.
    sensor_offset : float
        c, m, from the needle base back to the sensor origin.
    tip_load : float
        F_2, N: the tip load Q (or the total of the tip-peaked triangle).
    final_depth : float
        Insertion depth at the end, m, in (0, L].
    final_deflection : float
        True tip deflection at ``final_depth``, m.
    deflection_exponent : float
        p of δ(s) = final_deflection·(s/final_depth)^p, > 0.
    speed, rate : float
        Insertion speed (m/s) and sample rate (Hz).
    approach : float
        Travel before the tip touches the tissue, m, >= 0.
    force_noise, moment_noise : float
        Standard deviations of the Gaussian sensor noise, N and N·m.
    force_bias, moment_bias : float
        Constant sensor offsets, N and N·m.
    seed : int or None
        Seed of :func:`numpy.random.default_rng`.

    Returns
    -------
    SyntheticRecording
    """
    if distribution not in DISTRIBUTIONS:
        raise ValueError(f"distribution must be one of {sorted(DISTRIBUTIONS)} (got {distribution!r})")
    L = check_positive("needle_length", needle_length, "m")
    ei = check_positive("flexural_rigidity", flexural_rigidity, "N·m²")
    c = float(sensor_offset)
    q = float(tip_load)
    d_end = check_positive("final_depth", final_depth, "m")
    if d_end > L:
        raise ValueError(f"final_depth must be <= needle_length {L:g} m (got {d_end:g})")
    p = check_positive("deflection_exponent", deflection_exponent)
    v = check_positive("speed", speed, "m/s")
    fs = check_positive("rate", rate, "Hz")
    a0 = check_nonnegative("approach", approach, "m")
    sf = check_nonnegative("force_noise", force_noise, "N")
    sm = check_nonnegative("moment_noise", moment_noise, "N·m")
    n = int(math.floor((d_end + a0) / v * fs + 1e-9)) + 1
    time = np.arange(n) / fs
    depth = np.minimum(v * time - a0, d_end)
    s = np.where(depth > 0, depth, 0.0)
    inside = depth > 0
    (w1, b1), (w2, b2) = (_MOMENTS[k] for k in DISTRIBUTIONS[distribution])
    g1 = (2 * L**3 - 3 * L**2 * w1 * s + b1 * s**3) / (6 * ei)
    g2 = (2 * L**3 - 3 * L**2 * w2 * s + b2 * s**3) / (6 * ei)
    delta = np.where(inside, float(final_deflection) * (s / d_end) ** p, 0.0)
    f2 = np.where(inside, q, 0.0)
    f1 = np.where(inside, (f2 * g2 - delta) / g1, 0.0)
    fr = f1 - f2
    mr = f1 * (L - w1 * s + c) - f2 * (L - w2 * s + c)
    rng = np.random.default_rng(seed)
    force = fr + float(force_bias) + sf * rng.standard_normal(n)
    moment = mr + float(moment_bias) + sm * rng.standard_normal(n)
    return SyntheticRecording(
        time=time,
        depth=depth,
        force=force,
        moment=moment,
        true_force=fr,
        true_moment=mr,
        true_deflection=delta,
        load_1=f1,
        load_2=f2,
        distribution=distribution,
        needle_length=L,
        flexural_rigidity=ei,
        sensor_offset=c,
    )


def synthetic_axial_recording(
    *,
    thickness: float = 0.02,
    axial_force: float = 0.5,
    friction_per_length: float = 10.0,
    bevel_length: float = 3.5e-3,
    puncture_depth: float = 1e-3,
    travel_after_exit: float = 0.02,
    approach: float = 0.003,
    speed: float = 0.005,
    rate: float = 200.0,
    noise: float = 0.005,
    bias: float = 0.0,
    seed: int | None = 0,
) -> AxialForceRecording:
    """Axial force of a short needle pushed through a thin sample (Rossa et al. Fig. 10).

    Parameters
    ----------
    thickness : float
        d_1, m.
    axial_force : float
        P, N, axial component of the cutting force.
    friction_per_length : float
        b, N/m.
    bevel_length : float
        Depth over which the tip force falls to 0 after exit, m (> 0).
    puncture_depth : float
        Depth over which P builds up after contact, m (> 0).
    travel_after_exit : float
        Depth recorded past the exit surface, m.
    approach : float
        Travel before contact, m.
    speed, rate : float
        m/s and Hz (samples also carry time).
    noise, bias : float
        Gaussian noise σ and constant offset, N.
    seed : int or None

    Returns
    -------
    AxialForceRecording
    """
    d1 = check_positive("thickness", thickness, "m")
    pf = check_nonnegative("axial_force", axial_force, "N")
    b = check_nonnegative("friction_per_length", friction_per_length, "N/m")
    lb = check_positive("bevel_length", bevel_length, "m")
    dp = check_positive("puncture_depth", puncture_depth, "m")
    after = check_positive("travel_after_exit", travel_after_exit, "m")
    a0 = check_nonnegative("approach", approach, "m")
    v = check_positive("speed", speed, "m/s")
    fs = check_positive("rate", rate, "Hz")
    sd = check_nonnegative("noise", noise, "N")
    n = int(math.floor((a0 + d1 + after) / v * fs + 1e-9)) + 1
    time = np.arange(n) / fs
    d = v * time - a0
    cut = pf * np.clip(d / dp, 0.0, 1.0) * np.clip(1.0 - (d - d1) / lb, 0.0, 1.0)
    fric = b * np.clip(d, 0.0, d1)
    rng = np.random.default_rng(seed)
    force = cut + fric + float(bias) + sd * rng.standard_normal(n)
    return AxialForceRecording(d, force, time, np.arange(2, n + 2, dtype=np.int64), "synthetic")
