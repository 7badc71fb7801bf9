"""The nearest vertex of a polyline for the pixels near it, for the longitudinal generator's band coverage.

:func:`nearest_vertex` answers what ``scipy.spatial.cKDTree(points).query(pix,
distance_upper_bound=reach)`` answers: each pixel's distance to the nearest
vertex, ``inf`` where none is nearer than ``reach``, and that vertex's index
(``len(points)`` where none; between equally near vertices that are not an
end of the polyline, either one). Once numba is loaded it runs a compiled search
instead, which gives the same numbers bit for bit: the candidates of a pixel
are the vertices within ``reach`` of it in x (found by bisection in the
vertices sorted by x, a superset of those within ``reach``), the squared
distance is ``dx * dx + dy * dy`` as the tree computes it, the distance its
square root. Where the answer could depend on how the tree breaks a tie or
on the last bit of the bound's test (two vertices equally near when one of
them is an end of the polyline; a squared distance within a few ulps of
``reach**2``), the tree answers the whole call. tests/imaging/test_band.py
holds the two to each other.
"""

from __future__ import annotations

import numpy as np

from ..model import kernel as _kernel
from ..model.kernel import jit

__all__: list[str] = []

#: The tree's time per pixel queried (dense vertices, 0.25 px apart), s: sizes the work told to the kernel switch.
_S_PER_PIXEL = 2.8e-7


def nearest_vertex(points: np.ndarray, pix: np.ndarray, reach: float, *, compiled: bool | None = None):
    """(distance, index) of each pixel's nearest vertex within ``reach`` (module docstring).

    Parameters
    ----------
    points : (n, 2) float array
        The polyline's vertices (x, y), px; n >= 1.
    pix : (m, 2) float array
        The pixels (x, y), px.
    reach : float
        Vertices at ``reach`` or farther do not count, px.
    compiled : bool or None
        Force the compiled search (True, where numba is available) or the tree (False); None: the
        kernel switch decides (:func:`needlebend.model.kernel.active`).

    Returns
    -------
    dist : (m,) float array
        ``inf`` where no vertex is nearer than ``reach``.
    idx : (m,) int array
        ``len(points)`` where none.
    """
    use = _kernel.active(pix.shape[0] * _S_PER_PIXEL * _kernel.WORK_THRESHOLD) if compiled is None \
        else compiled and _kernel.compiled_available()
    if use and points.shape[0] >= 2:
        vx, vy = np.ascontiguousarray(points[:, 0]), np.ascontiguousarray(points[:, 1])
        order = np.argsort(vx, kind="stable")
        dist = np.empty(pix.shape[0])
        idx = np.empty(pix.shape[0], dtype=np.intp)
        if _search(np.ascontiguousarray(pix[:, 0]), np.ascontiguousarray(pix[:, 1]), vx, vy, order,
                   np.ascontiguousarray(vx[order]), float(reach), dist, idx):
            return dist, idx
    from scipy.spatial import cKDTree

    return cKDTree(points).query(pix, distance_upper_bound=reach)


@jit
def _search(px, py, vx, vy, order, xs, reach, dist, idx):
    """The compiled search into ``dist`` and ``idx``; False (the tree must answer) where a tie or the bound is unclear."""
    n = vx.size
    last = n - 1
    r2 = reach * reach
    close = 8.0 * 2.220446049250313e-16 * r2  # a squared distance this close to reach**2: the bound's test is unclear
    window = reach * (1.0 + 1e-12) + 1e-12
    for i in range(px.size):
        x, y = px[i], py[i]
        lo = np.searchsorted(xs, x - window)
        hi = np.searchsorted(xs, x + window, side="right")
        best = np.inf
        at = n
        tie_end = False
        for k in range(lo, hi):
            j = order[k]
            dx = x - vx[j]
            dy = y - vy[j]
            d2 = dx * dx + dy * dy
            if d2 < best:
                best = d2
                at = j
                tie_end = False
            elif d2 == best and (j == 0 or j == last or at == 0 or at == last):
                tie_end = True
        if abs(best - r2) <= close:
            return False
        if best < r2:
            if tie_end:
                return False
            dist[i] = np.sqrt(best)
            idx[i] = at
        else:
            dist[i] = np.inf
            idx[i] = n
    return True
