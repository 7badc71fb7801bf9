"""Benchmark of the shape fit: Q, k0, k1 from 5 shapes x 50 points (``fit_observations``), against a baseline.

The baseline is the direct formulation: the same residuals over every point,
trust-region least squares (scipy's default ``trf``) on (log Q, log k0, k1)
from the same start. ``fit_observations`` fits (log Q, log(T(s_ref)/Q), k1)
with the dogbox method instead, where the data's valley is nearly aligned
with the axes (docs/observations.md). Both run here, in the same process, on
the same inputs; one evaluation of the 5 shapes is timed too (every fit costs
a few tens of them).

Run: ``.venv/bin/python benchmarks/shapes.py [--quick]``. Prints medians
over repeats; the figures depend on the machine (printed first). Target:
<= 20 ms for the fit.
"""

from __future__ import annotations

import argparse
import math

import numpy as np
from scipy import optimize

import needlebend as nb
from needlebend.model import fit as fit_module
from needlebend.model.fit import fit_observations
from needlebend.model.observations import Observation, ObservationSet

import statistics
import time

from _bench import machine, median_time  # noqa: E402 (benchmarks/ is on sys.path)


def median_cpu(fn, repeat: int) -> float:
    """Median process CPU time of one call, s: less sensitive than wall time to other processes on the machine."""
    times = []
    for _ in range(repeat):
        t0 = time.process_time()
        fn()
        times.append(time.process_time() - t0)
    return statistics.median(times)

Q, K0, K1 = 2.0, 800.0, 1.5
DEPTHS = (0.06, 0.08, 0.10, 0.12, 0.14)
POINTS = 50
NOISE = 20e-6  # m, SD of each point


def observations(model: nb.LumpedModel, rng: np.random.Generator) -> ObservationSet:
    length = model.needle.length
    out = []
    for d in DEPTHS:
        sh = model.shape(d, Q, K0, K1)
        axial = np.linspace(-0.02, d - 1e-3, POINTS)
        lateral = np.interp(axial + length - d, sh.axial, sh.lateral) + rng.normal(0.0, NOISE, POINTS)
        out.append(Observation.shape(d, axial, lateral, NOISE))
    return ObservationSet(tuple(out))


def baseline(model: nb.LumpedModel, obs: ObservationSet):
    """trf on (log Q, log k0, k1) from the start fit_observations uses."""
    prob = fit_module._Problem(model, obs, None, None, False)
    w = fit_module._weights(obs)
    x0, _, _ = fit_module._start(prob, 1.0, w, (0.0, 4.0))
    q0, k00, k10, _ = prob.unpack(x0)
    top = math.log(model.max_tip_load)

    def residual(x):
        return prob.misfit(math.exp(x[0]), math.exp(x[1]), x[2], 0.0) * w

    start = [math.log(q0), math.log(k00), k10]
    lb = [top - 55.0, math.log(k00) - 27.6, 0.0]
    ub = [top, math.log(k00) + 27.6, 4.0]
    return optimize.least_squares(residual, start, bounds=(lb, ub), xtol=1e-10, ftol=1e-10, gtol=1e-10)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer repeats")
    args = parser.parse_args()
    repeat = 5 if args.quick else 15
    model = nb.LumpedModel(nb.PAPER_NEEDLE)
    obs = observations(model, np.random.default_rng(0))
    print(machine())
    print(f"{len(DEPTHS)} shapes x {POINTS} points, Q = {Q} N, k0 = {K0}, k1 = {K1}, noise {NOISE * 1e6:g} um; medians of {repeat}")
    prob = fit_module._Problem(model, obs, None, None, False)
    t_eval = median_time(lambda: prob.misfit(Q, K0, K1, 0.0), repeat, 20)
    result = fit_observations(model, obs)
    t_fit = median_time(lambda: fit_observations(model, obs), repeat)
    c_fit = median_cpu(lambda: fit_observations(model, obs), repeat)
    base = baseline(model, obs)
    t_base = median_time(lambda: baseline(model, obs), repeat)
    c_base = median_cpu(lambda: baseline(model, obs), repeat)
    print(f"one evaluation of the {len(DEPTHS)} shapes      {t_eval * 1e3:8.3f} ms")
    print(
        f"fit_observations (Q, k0, k1)       {t_fit * 1e3:8.2f} ms wall, {c_fit * 1e3:6.2f} ms CPU   "
        f"{result.evaluations} evaluations, "
        f"Q = {result.tip_load:.4f} N, k1 = {result.k1:.4f}"
    )
    print(
        f"baseline trf on (log Q, log k0, k1) {t_base * 1e3:7.2f} ms wall, {c_base * 1e3:6.2f} ms CPU   "
        f"{base.nfev + 3 * base.njev} evaluations, "
        f"Q = {math.exp(base.x[0]):.4f} N, k1 = {base.x[2]:.4f}"
    )
    print(f"speed-up {t_base / t_fit:.2f}x; target <= 20 ms (wall): {'met' if t_fit <= 0.020 else 'NOT met'}")


if __name__ == "__main__":
    main()
