r"""Compiled kernels of the lumped model (Rossa et al. eq. 9–12) and of its identification (§IV, eq. 14).

The same backward sweep as :mod:`needlebend.model.lumped` (whose pure-Python
loops stay the reference the tests compare with, to 1e-12), written as
plain loops over arrays and compiled by numba where the work pays for it
(:mod:`needlebend.model.kernel`). From the tip to the clamp:

.. math:: a_k = a_{k-1} + \ell\cos\psi_k,\quad b_k = b_{k-1} - \ell\sin\psi_k,\quad
          \psi_{k+1} = \psi_k + Q\,a_k\,\frac{w_k}{K + k_0 s_k^{k_1}},

and the tip deflection is sin ψ·a + cos ψ·b after the last flexible joint.
"""

from __future__ import annotations

import math

import numpy as np

from .kernel import jit

__all__ = ["sweep", "sweep_grid", "sweep_grid_numpy", "tip_at", "tip_path", "root_k0", "pattern_search_eq14", "family_k0"]


@jit
def sweep(weights, s_pow, stiffness, ell, q, k0):
    """Tip deflection from the joint weights w_k and s_k^k1 of the flexible joints (eq. 11–12)."""
    psi = 0.0
    arm = 0.0
    side = 0.0
    for j in range(weights.size):
        arm += ell * math.cos(psi)
        side -= ell * math.sin(psi)
        psi += q * arm * weights[j] / (stiffness + k0 * s_pow[j])
    return math.sin(psi) * arm + math.cos(psi) * side


@jit
def sweep_grid(weights, s_pow, stiffness, ell, q, log_k0, out):
    """:func:`sweep` at k0 = exp(u) for every u of ``log_k0``, into ``out``: the scan in ln k0 of ``k0_roots``.

    Each point takes the same operations in the same order as :func:`sweep`
    (so the values are bit for bit those of one call per point); the loop
    over the joints is outside the loop over the points, so that the
    independent chains of neighbouring points overlap in the CPU rather than
    wait on each other's sin/cos.
    """
    n = log_k0.size
    k0 = np.empty(n)
    psi = np.zeros(n)
    arm = np.zeros(n)
    side = np.zeros(n)
    for i in range(n):
        k0[i] = math.exp(log_k0[i])
    for j in range(weights.size):
        w, sp = weights[j], s_pow[j]
        for i in range(n):
            p = psi[i]
            a = arm[i] + ell * math.cos(p)
            side[i] -= ell * math.sin(p)
            arm[i] = a
            psi[i] = p + q * a * w / (stiffness + k0[i] * sp)
    for i in range(n):
        out[i] = math.sin(psi[i]) * arm[i] + math.cos(psi[i]) * side[i]


def sweep_grid_numpy(weights, s_pow, stiffness, ell, q, log_k0) -> np.ndarray:
    """:func:`sweep_grid` without the compiler: numpy over the points, one joint at a time (the fallback).

    The same operations per point as the Python reference sweep
    (``lumped._DepthEvaluator.raw_python``), k0 = exp(u) taken by ``math.exp``
    as the scalar path does; equal to it wherever numpy's sin/cos are the C
    library's (to an ulp elsewhere).
    """
    u = np.asarray(log_k0, dtype=float)
    k0 = np.array([math.exp(x) for x in u.tolist()])
    psi = np.zeros(u.size)
    arm = np.zeros(u.size)
    side = np.zeros(u.size)
    for w, sp in zip(np.asarray(weights, float).tolist(), np.asarray(s_pow, float).tolist()):
        arm += ell * np.cos(psi)
        side -= ell * np.sin(psi)
        psi += q * arm * w / (stiffness + k0 * sp)
    return np.sin(psi) * arm + np.cos(psi) * side


@jit
def _weight(paper, tau):
    """Joint weight at τ = d/ℓ − k (the scheme's, as ``lumped._weight_scalar``)."""
    a = min(max(tau + 1.0, 0.0), 1.0)
    if paper:
        return a
    b = min(max(tau, 0.0), 1.0)
    return 0.5 * a * a + b - 0.5 * b * b


@jit
def tip_at(x, paper, s_pow, stiffness, ell, q, k0):
    """Tip deflection at depth x (in links) with s_k^k1 of every joint: full-weight joints, then the tail."""
    n = s_pow.size
    n_tail = 1 if paper else 2
    full = min(max(int(math.floor(x)) - (n_tail - 1), 0), n)
    psi = 0.0
    arm = 0.0
    side = 0.0
    for j in range(full):
        arm += ell * math.cos(psi)
        side -= ell * math.sin(psi)
        psi += q * arm / (stiffness + k0 * s_pow[j])
    for j in range(full, min(full + n_tail, n)):
        w = _weight(paper, x - (j + 1))
        if w == 0.0:
            break
        arm += ell * math.cos(psi)
        side -= ell * math.sin(psi)
        psi += q * arm * w / (stiffness + k0 * s_pow[j])
    return math.sin(psi) * arm + math.cos(psi) * side


@jit
def tip_path(x, paper, s_pow, stiffness, k0, q, ell, lateral, axial):
    """Tip positions at depths x (in links; snapped to joints within 1e-9), one shared sweep, into lateral/axial.

    As ``LumpedModel._tip_path_python``: the full-weight prefix of the sweep
    is shared by every depth, each depth adds its one or two partly flexible
    joints at the entry point.
    """
    n = s_pow.size
    n_tail = 1 if paper else 2
    p_max = 0
    for i in range(x.size):
        r = round(x[i])
        if abs(x[i] - r) < 1e-9:
            x[i] = r
        p_max = max(p_max, min(max(int(math.floor(x[i])) - (n_tail - 1), 0), n))
    psi_pre = np.empty(p_max + 1)
    arm_pre = np.empty(p_max + 1)
    side_pre = np.empty(p_max + 1)
    psi = arm = side = 0.0
    psi_pre[0] = arm_pre[0] = side_pre[0] = 0.0
    for j in range(p_max):
        arm += ell * math.cos(psi)
        side -= ell * math.sin(psi)
        psi += q * (1.0 / (stiffness + k0 * s_pow[j])) * arm
        psi_pre[j + 1] = psi
        arm_pre[j + 1] = arm
        side_pre[j + 1] = side
    for i in range(x.size):
        full = min(max(int(math.floor(x[i])) - (n_tail - 1), 0), n)
        psi, arm, side = psi_pre[full], arm_pre[full], side_pre[full]
        reach = full
        for t in range(1, n_tail + 1):
            k = full + t
            if k <= n:
                w = _weight(paper, x[i] - k)
                arm += ell * math.cos(psi)
                side -= ell * math.sin(psi)
                psi += q * arm * w * (1.0 / (stiffness + k0 * s_pow[k - 1]))
                reach = k
        lateral[i] = math.sin(psi) * arm + math.cos(psi) * side
        axial[i] = (n - reach) * ell + math.cos(psi) * arm - math.sin(psi) * side


@jit
def _brent(weights, s_pow, stiffness, ell, q, defl, a, b, fa, fb, xtol, rtol, maxiter):
    """Brent's method on g(u) = (v(e^u) − v_obs)/v_obs in [a, b], g(a)·g(b) < 0; (root, evaluations, iterations)."""
    c, fc = a, fa
    d = e = b - a
    evals = 0
    for it in range(1, maxiter + 1):
        if fb * fc > 0.0:
            c, fc = a, fa
            d = e = b - a
        if abs(fc) < abs(fb):
            a, b, c = b, c, b
            fa, fb, fc = fb, fc, fb
        tol = 2.0 * rtol * abs(b) + 0.5 * xtol
        m = 0.5 * (c - b)
        if abs(m) <= tol or fb == 0.0:
            return b, evals, it
        if abs(e) >= tol and abs(fa) > abs(fb):
            s = fb / fa
            if a == c:
                p = 2.0 * m * s
                qq = 1.0 - s
            else:
                r = fb / fc
                t = fa / fc
                p = s * (2.0 * m * t * (t - r) - (b - a) * (r - 1.0))
                qq = (t - 1.0) * (r - 1.0) * (s - 1.0)
            if p > 0.0:
                qq = -qq
            else:
                p = -p
            if 2.0 * p < min(3.0 * m * qq - abs(tol * qq), abs(e * qq)):
                e, d = d, p / qq
            else:
                d = e = m
        else:
            d = e = m
        a, fa = b, fb
        b += d if abs(d) > tol else (tol if m > 0 else -tol)
        fb = (sweep(weights, s_pow, stiffness, ell, q, math.exp(b)) - defl) / defl
        evals += 1
    return b, evals, maxiter


@jit
def root_k0(weights, s_pow, stiffness, ell, q, defl, u0):
    """The k0 reproducing ``defl`` where v(k0) decreases (the monotone regime), bracketed from ln k0 = u0.

    The bracketing of :func:`needlebend.model.k0_roots._monotone_root` (±2.3, then steps doubling
    from 4.6), refined by Brent's method to 1e-12 in ln k0. Returns (k0, evaluations, iterations);
    k0 = 0 when only k0 = 0 is left (the observation is the no-tissue deflection), −1 when none.
    """
    lo, hi = u0 - 2.3, u0 + 2.3
    g_lo = (sweep(weights, s_pow, stiffness, ell, q, math.exp(lo)) - defl) / defl
    g_hi = (sweep(weights, s_pow, stiffness, ell, q, math.exp(hi)) - defl) / defl
    evals = 2
    step = 4.6
    while g_lo < 0.0:
        hi, g_hi = lo, g_lo
        lo -= step
        step *= 2.0
        if lo < -745.0:
            g0 = (sweep(weights, s_pow, stiffness, ell, q, 0.0) - defl) / defl
            return (0.0 if abs(g0) <= 1e-12 else -1.0), evals + 1, 0
        g_lo = (sweep(weights, s_pow, stiffness, ell, q, math.exp(lo)) - defl) / defl
        evals += 1
    step = 4.6
    while g_hi > 0.0:
        lo, g_lo = hi, g_hi
        hi += step
        step *= 2.0
        if hi > 709.0:
            return -1.0, evals, 0
        g_hi = (sweep(weights, s_pow, stiffness, ell, q, math.exp(hi)) - defl) / defl
        evals += 1
    if g_lo == 0.0:
        return math.exp(lo), evals, 0
    if g_hi == 0.0:
        return math.exp(hi), evals, 0
    u, n_ev, iters = _brent(weights, s_pow, stiffness, ell, q, defl, lo, hi, g_lo, g_hi, 1e-12,
                            4.0 * 2.220446049250313e-16, 100)
    return math.exp(u), evals + n_ev, iters


@jit
def _cost_eq14(weights, s, n_flex, stiffness, ell, q, observed, k0, k1, s_pow):
    """Eq. (14) summed over the observations: Σ |(|v̂_j| − |v_j|)/v̂_j|; s_pow is scratch (s_k^k1)."""
    for k in range(s.size):
        s_pow[k] = s[k] ** k1
    total = 0.0
    for j in range(observed.size):
        m = n_flex[j]
        v = sweep(weights[j, :m], s_pow[:m], stiffness, ell, q, k0)
        total += abs((abs(v) - observed[j]) / v)
    return total


@jit
def pattern_search_eq14(weights, s, n_flex, stiffness, ell, q, observed, k1_fixed, x0, lower, upper, scale,
                        initial_mesh, mesh_tol, fun_tol, max_iter, max_evals, x_out):
    """``pattern_search`` (model.pattern_search, the same polls in the same order) on eq. (14) over x = (log10 k0[, k1]).

    ``k1_fixed`` is NaN when k1 is searched (x has 2 entries), else k1.
    Returns (f, iterations, evaluations, mesh, converged, reason) with the final x in ``x_out``;
    reason 0 target, 1 fun_tol, 2 mesh_tol, 3 max_iter, 4 max_evals.
    """
    nvar = x0.size
    s_pow = np.empty(s.size)
    x = np.empty(nvar)
    trial = np.empty(nvar)
    for i in range(nvar):
        x[i] = min(max(x0[i], lower[i]), upper[i])
    k1 = x[1] if nvar == 2 else k1_fixed
    f = _cost_eq14(weights, s, n_flex, stiffness, ell, q, observed, 10.0 ** x[0], k1, s_pow)
    evals, mesh, reason, converged = 1, initial_mesh, 3, False
    it = 0
    gain = 0.0
    for it in range(1, max_iter + 1):
        if f <= 0.0:
            reason, converged = 0, True
            break
        improved = False
        for dnum in range(2 * nvar):
            axis = dnum % nvar
            sign = 1.0 if dnum < nvar else -1.0
            same = True
            for i in range(nvar):
                step = mesh * scale[i] * sign if i == axis else 0.0
                trial[i] = min(max(x[i] + step, lower[i]), upper[i])
                if trial[i] != x[i]:
                    same = False
            if same:
                continue
            k1t = trial[1] if nvar == 2 else k1_fixed
            f_trial = _cost_eq14(weights, s, n_flex, stiffness, ell, q, observed, 10.0 ** trial[0], k1t, s_pow)
            evals += 1
            if f_trial < f:
                gain = f - f_trial
                for i in range(nvar):
                    x[i] = trial[i]
                f = f_trial
                improved = True
                break
            if evals >= max_evals:
                break
        if evals >= max_evals:
            reason = 4
            break
        if improved:
            if mesh < mesh_tol and gain < fun_tol * (1.0 + abs(f)):
                reason, converged = 1, True
                break
            mesh *= 2.0
        else:
            mesh *= 0.5
            if mesh < mesh_tol:
                reason, converged = 2, True
                break
    for i in range(nvar):
        x_out[i] = x[i]
    return f, it, evals, mesh, converged, reason


@jit
def family_k0(weights, s, stiffness, ell, q, defl, depth, k1s, out):
    """For each k1 of ``k1s``: the k0 reproducing one observation (monotone regime), into ``out`` (−1: none)."""
    s_pow = np.empty(s.size)
    for i in range(k1s.size):
        for k in range(s.size):
            s_pow[k] = s[k] ** k1s[i]
        u0 = math.log(stiffness) - k1s[i] * math.log(depth)
        out[i] = root_k0(weights, s_pow, stiffness, ell, q, defl, u0)[0]
