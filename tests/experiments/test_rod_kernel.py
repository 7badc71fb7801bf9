"""The simulator's compiled rod kernel: its Jacobian against finite differences, its band LU against a dense solve,
and the compiled functions against their Python source."""

from __future__ import annotations

import numpy as np
import pytest

from needlebend.experiments import rod_kernel as rk
from needlebend.experiments.simulator import SolverSettings, Tissue, _mesh
from needlebend.model.needle import PAPER_NEEDLE

NEEDLE = PAPER_NEEDLE


def _setup(memory: bool, seed: int = 0):
    """A bent rod state part-way into a two-layer tissue, with a recorded cut path."""
    rng = np.random.default_rng(seed)
    s = _mesh(NEEDLE.length, SolverSettings(n_elements=40, tip_zone=0.01, tip_refinement=4))
    n = s.size - 1
    depth = 0.0734
    z = np.zeros((n + 1, 6))
    theta = 0.05 * (s / NEEDLE.length) ** 2 + 1e-3 * rng.standard_normal(n + 1)
    z[:, 0] = s - NEEDLE.length + depth
    z[:, 1] = 0.01 * (s / NEEDLE.length) ** 3
    z[:, 2] = theta
    z[:, 3:] = rng.standard_normal((n + 1, 3)) * [1e-3, 0.5, 0.8]
    tissue = Tissue.homogeneous(2e5, 1.0, 0.3, 10.0)
    args = (np.array([0.0, 0.04]), np.array([2e5, 5e5]), np.array([10.0, 30.0]), 1e-3,
            np.array([0.0, 0.2]), np.array([1.0, 1.3]))
    path_x = np.linspace(0.0, depth - 0.0005, 60)
    path_y = 0.01 * (path_x / 0.1) ** 2
    state = np.empty((n + 1, 6))
    rk.node_state(z[:, 0].copy(), path_x, path_y, memory, *args, state)
    h = np.diff(s)
    return z, h, state, tissue


def _dense(ab, size):
    a = np.zeros((size, size))
    kv = rk.KL + rk.KU
    for c in range(size):
        for r in range(max(0, c - rk.KU), min(size, c + rk.KL + 1)):
            a[r, c] = ab[kv + r - c, c]
    return a


@pytest.mark.parametrize("memory", [False, True])
@pytest.mark.parametrize("follower", [False, True])
def test_jacobian_matches_finite_differences(memory, follower):
    z, h, state, _ = _setup(memory)
    ei, q, p = NEEDLE.flexural_rigidity, 1.3, 0.4
    size = z.size
    ab = np.empty((2 * rk.KL + rk.KU + 1, size), order="F")
    coupling = np.empty(size)
    rk.jacobian(z, h, ei, q, p, follower, state, ab, coupling)
    jac = _dense(ab, size)
    jac[:, size - 6 + 1] += coupling  # the rank-one term: the anchors follow y_tip

    def res(zz):
        out = np.empty(size)
        rk.residual(zz.reshape(-1, 6), h, ei, -0.1, q, p, follower, state, out)
        return out

    fd = np.empty((size, size))
    flat = z.ravel()
    for c in range(size):
        step = 1e-7 * max(1.0, abs(flat[c]))
        up, down = flat.copy(), flat.copy()
        up[c] += step
        down[c] -= step
        fd[:, c] = (res(up) - res(down)) / (2 * step)
    cols = np.arange(size)
    if memory:  # the Jacobian's path-slope term moves the anchors with x; the residual at a fixed state does not
        cols = cols[cols % 6 != 0]
    # the interval the surface cuts: its covered fractions depend on x, which the Jacobian leaves out
    x = z[:, 0]
    cut = np.flatnonzero((x[:-1] < 0) & (x[1:] > 0))
    rows = np.setdiff1d(np.arange(size), [3 + 6 * i + rk.RNY for i in cut] + [3 + 6 * i + rk.RNX for i in cut])
    j, f = jac[np.ix_(rows, cols)], fd[np.ix_(rows, cols)]
    row_scale = np.abs(fd[rows]).max(axis=1, keepdims=True)  # each equation on its own scale
    assert np.max(np.abs(j - f) / row_scale) < 1e-6


@pytest.mark.parametrize("seed", range(4))
def test_band_lu_solves_like_a_dense_solver(seed):
    rng = np.random.default_rng(seed)
    size = 97
    ab = np.zeros((2 * rk.KL + rk.KU + 1, size), order="F")
    ab[rk.KL:] = rng.standard_normal((rk.KL + rk.KU + 1, size))
    ab[rk.KL + rk.KU] *= 1e-3  # small diagonal: pivoting is needed
    a = _dense(ab, size)
    b = rng.standard_normal(size)
    piv = np.zeros(size, dtype=np.int64)
    work = ab.copy(order="F")
    assert rk.band_factor(work, piv) == 0
    x = b.copy()
    rk.band_solve(work, piv, x)
    assert np.allclose(x, np.linalg.solve(a, b), rtol=1e-9, atol=1e-9 * np.abs(x).max())


def test_zero_pivot_is_reported():
    size = 20
    ab = np.zeros((2 * rk.KL + rk.KU + 1, size), order="F")
    assert rk.band_factor(ab, np.zeros(size, dtype=np.int64)) == 1


def test_compiled_kernel_agrees_with_its_python_source():
    z, h, state, _ = _setup(True, seed=3)
    size = z.size
    out_c, out_p = np.empty(size), np.empty(size)
    rk.residual(z, h, NEEDLE.flexural_rigidity, -0.1, 1.1, 0.2, True, state, out_c)
    rk.residual.py_func(z, h, NEEDLE.flexural_rigidity, -0.1, 1.1, 0.2, True, state, out_p)
    assert np.allclose(out_c, out_p, rtol=1e-12, atol=1e-15)
