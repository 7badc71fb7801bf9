r"""Residual and Jacobian of the simulator's discrete rod (:mod:`needlebend.experiments.simulator`, R1–R3).

Plain loops over the nodes, compiled by numba where available
(:func:`needlebend.model.kernel.jit`). Unknowns per node i: z[i] = (x, y, θ,
m, n_x, n_y); equations: rows 0–2 the clamp (x_0 = x_base, y_0 = 0,
θ_0 = 0), rows 3 + 6i … 8 + 6i the trapezoidal (box) rule on interval i,
the last three rows the tip (m = 0, n = F_tip). The Jacobian is written in
LAPACK's general-band storage (``ab[KL + KU + r − c, c]``, the first KL rows
left for the factorisation's fill-in) and factorised here too (LU with
partial pivoting, the algorithm of LAPACK's gbtf2).

The x-dependent parts of the Jacobian (covered fractions at the entry point,
k(x), b(x)) are left out, as is the coupling of the newly cut tissue's anchors
to the tip's lateral position (handled by the caller as a rank-one term): the
residual is exact, so Newton converges to the exact discrete solution all the
same.
"""

from __future__ import annotations

import numpy as np

from ..model.kernel import jit

__all__ = ["KL", "KU", "newton", "node_state", "residual", "jacobian", "band_factor", "band_solve"]

KL, KU = 6, 7  # sub- and super-diagonals with the interval's equations in the order below
# row of each of an interval's equations within its six rows: ordered by their leftmost unknown, which
# keeps the band narrow (x, y, θ, m, n_x, n_y balances -> rows 0, 2, 3, 4, 5, 1)
RX, RY, RT, RM, RNX, RNY = 0, 2, 3, 4, 5, 1


@jit
def _blend(x, starts, values, transition):
    """A layer property at depth x: smooth steps (3t² − 2t³) of width ``transition`` between layers."""
    val = values[0]
    for j in range(1, starts.size):
        t = min(max((x - starts[j]) / transition + 0.5, 0.0), 1.0)
        val += t * t * (3.0 - 2.0 * t) * (values[j] - values[j - 1])
    return val


@jit
def _lagrange3(xo, x0, x1, x2, y0, y1, y2):
    return (y0 * (xo - x1) * (xo - x2) / ((x0 - x1) * (x0 - x2))
            + y1 * (xo - x0) * (xo - x2) / ((x1 - x0) * (x1 - x2))
            + y2 * (xo - x0) * (xo - x1) / ((x2 - x0) * (x2 - x1)))


@jit
def node_state(x, path_x, path_y, memory, starts, k_values, b_values, transition, grid, factor, out):
    """Per-node tissue state at node positions x: out[:, 0..5] = (k, b, anchor a, λ, path slope, inside).

    The anchor of a node's springs is y_p = a + λ·y_tip: on the recorded cut
    path by three-point Lagrange interpolation, and in the tissue cut during
    the current step (beyond the last recorded point) on the quadratic
    through the last two recorded points and the current tip (λ its weight).
    """
    n = x.size
    x_tip = x[n - 1]
    last = path_x.size - 1
    px_end = path_x[last]
    for i in range(n):
        xi = x[i]
        xc = max(xi, 0.0)
        k = _blend(xc, starts, k_values, transition)
        if grid.size > 0:
            k *= np.interp(xc, grid, factor)
        out[i, 0] = k
        out[i, 1] = _blend(xc, starts, b_values, transition)
        a = lam = slope = 0.0
        inside = xi >= 0.0
        if memory and inside:
            if xi > px_end and x_tip > px_end:  # tissue cut in this step
                if last == 0:
                    lam = (xi - path_x[0]) / (x_tip - path_x[0])
                    a = path_y[0] * (1.0 - lam)
                else:
                    x0, x1, y0, y1 = path_x[last - 1], px_end, path_y[last - 1], path_y[last]
                    a = y0 * (xi - x1) * (xi - x_tip) / ((x0 - x1) * (x0 - x_tip)) + y1 * (xi - x0) * (xi - x_tip) / (
                        (x1 - x0) * (x1 - x_tip))
                    lam = (xi - x0) * (xi - x1) / ((x_tip - x0) * (x_tip - x1))
            elif last >= 1:
                xo = min(xi, px_end)
                j = min(max(np.searchsorted(path_x, xo) - 1, 0), last - 1)
                if last >= 2:
                    j0 = min(max(j - 1, 0), last - 2)
                    a = _lagrange3(xo, path_x[j0], path_x[j0 + 1], path_x[j0 + 2], path_y[j0], path_y[j0 + 1],
                                   path_y[j0 + 2])
                else:
                    a = path_y[0] + (path_y[1] - path_y[0]) * (xo - path_x[0]) / (path_x[1] - path_x[0])
            if last >= 1:
                seg = min(max(np.searchsorted(path_x, xi) - 1, 0), last - 1)
                slope = (path_y[seg + 1] - path_y[seg]) / (path_x[seg + 1] - path_x[seg])
        out[i, 2] = a
        out[i, 3] = lam
        out[i, 4] = slope
        out[i, 5] = 1.0 if inside else 0.0


@jit
def _cover(xl, xr):
    """Foundation weights of an interval's two nodes: 1 inside, 0 outside, (a², 2a − a²) where the surface cuts it."""
    wl = 1.0 if xl >= 0.0 else 0.0
    wr = 1.0 if xr >= 0.0 else 0.0
    if xl < 0.0 < xr:
        a = xr / (xr - xl)
        wl = a * a
        wr = 2.0 * a - a * a
    return wl, wr


@jit
def residual(z, h, ei, x_base, q, p, follower, state, out):
    """Residual of the discrete rod (R1)–(R3) at z (shape (N + 1, 6)) into ``out`` (6(N + 1))."""
    n = h.size
    y_tip = z[n, 1]
    out[0] = z[0, 0] - x_base
    out[1] = z[0, 1]
    out[2] = z[0, 2]
    for i in range(n):
        hh = 0.5 * h[i]
        xl, yl, tl, ml, nxl, nyl = z[i, 0], z[i, 1], z[i, 2], z[i, 3], z[i, 4], z[i, 5]
        xr, yr, tr, mr, nxr, nyr = z[i + 1, 0], z[i + 1, 1], z[i + 1, 2], z[i + 1, 3], z[i + 1, 4], z[i + 1, 5]
        cl, sl, cr, sr = np.cos(tl), np.sin(tl), np.cos(tr), np.sin(tr)
        wl, wr = _cover(xl, xr)
        kl, bl, kr, br = state[i, 0], state[i, 1], state[i + 1, 0], state[i + 1, 1]
        ypl = state[i, 2] + state[i, 3] * y_tip
        ypr = state[i + 1, 2] + state[i + 1, 3] * y_tip
        fyl = -kl * (yl - ypl) - bl * sl
        fyr = -kr * (yr - ypr) - br * sr
        r = 3 + 6 * i
        out[r + RX] = xr - xl - hh * (cl + cr)
        out[r + RY] = yr - yl - hh * (sl + sr)
        out[r + RT] = tr - tl - hh * (ml + mr) / ei
        out[r + RM] = mr - ml + hh * ((cl * nyl - sl * nxl) + (cr * nyr - sr * nxr))
        out[r + RNX] = nxr - nxl - hh * (wl * bl * cl + wr * br * cr)
        out[r + RNY] = nyr - nyl + hh * (wl * fyl + wr * fyr)
    ct, st = np.cos(z[n, 2]), np.sin(z[n, 2])
    if follower:
        ftx, fty = -q * st - p * ct, q * ct - p * st
    else:
        ftx, fty = -p, q
    top = 6 * n + 3
    out[top] = z[n, 3]
    out[top + 1] = z[n, 4] - ftx
    out[top + 2] = z[n, 5] - fty


@jit
def coupling_column(z, h, state, out):
    """d(residual)/d(y_tip) through the anchors of the newly cut tissue (the rank-one term), into ``out``."""
    out[:] = 0.0
    for i in range(h.size):
        hh = 0.5 * h[i]
        wl, wr = _cover(z[i, 0], z[i + 1, 0])
        out[3 + 6 * i + RNY] = hh * (wl * state[i, 0] * state[i, 3] + wr * state[i + 1, 0] * state[i + 1, 3])


@jit
def _put(ab, r, c, v):
    ab[KL + KU + r - c, c] = v


@jit
def jacobian(z, h, ei, q, p, follower, state, ab, coupling):
    """Newton matrix at z into the band storage ``ab`` (shape (2KL + KU + 1, 6(N + 1)), zeroed here).

    ``coupling`` receives the column that couples the lateral balances to
    y_tip through the anchors of the newly cut tissue (the rank-one term).
    """
    n = h.size
    ab[:, :] = 0.0
    coupling_column(z, h, state, coupling)
    for c in range(3):
        _put(ab, c, c, 1.0)
    for i in range(n):
        hh = 0.5 * h[i]
        r, L, R = 3 + 6 * i, 6 * i, 6 * (i + 1)
        tl, tr = z[i, 2], z[i + 1, 2]
        cl, sl, cr, sr = np.cos(tl), np.sin(tl), np.cos(tr), np.sin(tr)
        wl, wr = _cover(z[i, 0], z[i + 1, 0])
        kl, kr = hh * wl * state[i, 0], hh * wr * state[i + 1, 0]
        bl, br = hh * wl * state[i, 1], hh * wr * state[i + 1, 1]
        _put(ab, r + RX, L, -1.0)
        _put(ab, r + RX, R, 1.0)
        _put(ab, r + RX, L + 2, hh * sl)
        _put(ab, r + RX, R + 2, hh * sr)
        _put(ab, r + RY, L + 1, -1.0)
        _put(ab, r + RY, R + 1, 1.0)
        _put(ab, r + RY, L + 2, -hh * cl)
        _put(ab, r + RY, R + 2, -hh * cr)
        _put(ab, r + RT, L + 2, -1.0)
        _put(ab, r + RT, R + 2, 1.0)
        _put(ab, r + RT, L + 3, -hh / ei)
        _put(ab, r + RT, R + 3, -hh / ei)
        _put(ab, r + RM, L + 3, -1.0)
        _put(ab, r + RM, R + 3, 1.0)
        _put(ab, r + RM, L + 2, hh * (-sl * z[i, 5] - cl * z[i, 4]))
        _put(ab, r + RM, R + 2, hh * (-sr * z[i + 1, 5] - cr * z[i + 1, 4]))
        _put(ab, r + RM, L + 4, -hh * sl)
        _put(ab, r + RM, R + 4, -hh * sr)
        _put(ab, r + RM, L + 5, hh * cl)
        _put(ab, r + RM, R + 5, hh * cr)
        _put(ab, r + RNX, L + 4, -1.0)
        _put(ab, r + RNX, R + 4, 1.0)
        _put(ab, r + RNX, L + 2, bl * sl)
        _put(ab, r + RNX, R + 2, br * sr)
        _put(ab, r + RNY, L + 5, -1.0)
        _put(ab, r + RNY, R + 5, 1.0)
        _put(ab, r + RNY, L + 1, -kl)
        _put(ab, r + RNY, R + 1, -kr)
        _put(ab, r + RNY, L + 2, -bl * cl)
        _put(ab, r + RNY, R + 2, -br * cr)
        # the springs move with the nodes' x along the sloping recorded path (not in newly cut tissue)
        if state[i, 3] == 0.0:
            _put(ab, r + RNY, L, kl * state[i, 4] * state[i, 5])
        if state[i + 1, 3] == 0.0:
            _put(ab, r + RNY, R, kr * state[i + 1, 4] * state[i + 1, 5])
    ct, st = np.cos(z[n, 2]), np.sin(z[n, 2])
    if follower:
        dfx, dfy = -q * ct + p * st, -q * st - p * ct
    else:
        dfx, dfy = 0.0, 0.0
    top, T = 6 * n + 3, 6 * n
    _put(ab, top, T + 3, 1.0)
    _put(ab, top + 1, T + 4, 1.0)
    _put(ab, top + 2, T + 5, 1.0)
    _put(ab, top + 1, T + 2, -dfx)
    _put(ab, top + 2, T + 2, -dfy)


@jit
def band_factor(ab, piv):
    """LU factorisation with partial pivoting of the band matrix in ``ab`` (in place; LAPACK gbtf2's algorithm).

    Returns 0, or j + 1 when the pivot of column j is exactly zero (singular).
    """
    n = ab.shape[1]
    kv = KL + KU
    ju = 0
    info = 0
    for j in range(n):
        km = min(KL, n - 1 - j)
        jp = 0
        big = abs(ab[kv, j])
        for r in range(1, km + 1):
            v = abs(ab[kv + r, j])
            if v > big:
                big, jp = v, r
        piv[j] = j + jp
        if ab[kv + jp, j] == 0.0:
            if info == 0:
                info = j + 1
            continue
        ju = max(ju, min(j + KU + jp, n - 1))
        if jp != 0:
            for c in range(j, ju + 1):
                a, b = kv + j - c, kv + j + jp - c
                ab[a, c], ab[b, c] = ab[b, c], ab[a, c]
        inv = 1.0 / ab[kv, j]
        for r in range(1, km + 1):
            ab[kv + r, j] *= inv
        for c in range(j + 1, ju + 1):
            u = ab[kv + j - c, c]
            if u != 0.0:
                for r in range(1, km + 1):
                    ab[kv + j + r - c, c] -= ab[kv + r, j] * u
    return info


@jit
def band_solve(ab, piv, b):
    """Solve A x = b in place with the factors of :func:`band_factor`."""
    n = ab.shape[1]
    kv = KL + KU
    for j in range(n - 1):
        lm = min(KL, n - 1 - j)
        p = piv[j]
        if p != j:
            b[j], b[p] = b[p], b[j]
        bj = b[j]
        if bj != 0.0:
            for r in range(1, lm + 1):
                b[j + r] -= ab[kv + r, j] * bj
    for j in range(n - 1, -1, -1):
        b[j] /= ab[kv, j]
        bj = b[j]
        if bj != 0.0:
            for r in range(max(0, j - kv), j):
                b[r] -= ab[kv + r - j, j] * bj


@jit
def newton(z, h, ei, length, x_base, q, p, follower, path_x, path_y, memory, starts, k_values, b_values, transition,
           grid, factor, tol, max_iterations, reuse, state, res, ab, piv, coupling, step):
    """Newton's method on the rod from the guess z (updated in place); the iterations used, or −1.

    The matrix is factorised at the first iteration and, with ``reuse``, kept
    while each update shrinks the previous one at least tenfold (else
    refactorised at the current iterate; without ``reuse`` at every
    iteration: plain Newton); the anchors of the newly cut tissue follow the tip
    through a rank-one (Sherman–Morrison) term. Stops when every angle update
    is below ``tol`` (rad) and every position update below ``tol``·length.
    Returns −1 when it did not converge, −2 on a zero pivot.
    """
    n_nodes = z.shape[0]
    j_tip = 6 * (n_nodes - 1) + 1
    prev = np.inf
    fresh = False
    factorised = False
    for it in range(1, max_iterations + 1):
        node_state(z[:, 0], path_x, path_y, memory, starts, k_values, b_values, transition, grid, factor, state)
        residual(z, h, ei, x_base, q, p, follower, state, res)
        if not factorised:
            jacobian(z, h, ei, q, p, follower, state, ab, coupling)
            if band_factor(ab, piv) != 0:
                return -2
            band_solve(ab, piv, coupling)
            factorised = fresh = True
        for k in range(res.size):
            step[k] = -res[k]
        band_solve(ab, piv, step)
        scale = step[j_tip] / (1.0 + coupling[j_tip])
        size = 0.0
        for i in range(n_nodes):
            for c in range(6):
                d = step[6 * i + c] - coupling[6 * i + c] * scale
                z[i, c] += d
                if c == 2:
                    size = max(size, abs(d))
                elif c < 2:
                    size = max(size, abs(d) / length)
        if size < tol:
            return it
        if not reuse or (size > 0.1 * prev and not fresh):
            factorised = False
        fresh = False
        prev = size
    return -1
