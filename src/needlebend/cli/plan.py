"""``needlebend plan``: where to rotate the bevel 180° so that the tip reaches a target.

Identifies a path model (path-memory by default, or the nonholonomic
constant-curvature baseline) from the observations, then plans the flips with
:func:`needlebend.model.planning.plan`. :func:`register` adds the command to the
main ``needlebend`` group. mm on the command line, SI inside.
"""

from __future__ import annotations

import click
import numpy as np
from rich.console import Console
from rich.table import Table

from .._checks import LengthError
from ..model.nonholonomic import NonholonomicModel
from ..model.path_fit import identify_layered_path, identify_path
from ..model.path_memory import PathMemoryModel
from ..model.planning import MAX_FLIPS, plan
from .common import FLOAT, Integer, Number, build_needle, emit_json, needle_options, parse_pair, reword

__all__ = ["register", "plan_cmd"]

MODELS = {"path-memory": PathMemoryModel, "nonholonomic": NonholonomicModel}

#: The planner's parameter names as the command's flags (longer names first: whole phrases are re-worded).
FLAGS = {
    "flips already made": "--flip-mm", "flips": "--flip-mm values", "current_depth": "--current-depth-mm",
    "target_depth": "--target-depth-mm", "target_offset": "--target-offset-mm", "min_spacing": "--min-spacing-mm",
    "max_flips": "--max-flips", "tip_offset": "--tip-offset-mm", "boundary": "--boundary-mm",
    "plane_depth": "--probe-depth-mm", "observation": "--observe no.", "tip_load": "--tip-load-n",
}


def _said(fn):
    """``fn()`` with a library error said with the flags, lengths in mm."""
    try:
        return fn()
    except LengthError as exc:
        raise click.UsageError(reword(exc.say(1e3, "mm"), FLAGS)) from None
    except ValueError as exc:
        raise click.UsageError(reword(str(exc).splitlines()[0], FLAGS)) from None


_MM = Number(unit="mm")


@click.command("plan")
@needle_options
@click.option("--tip-load-n", type=Number(positive=True, unit="N"), required=True,
              help="Transverse tip load Q, N (> 0), before any flip.")
@click.option("--observe", "observe", multiple=True, required=True, metavar="DEPTH_MM:OFFSET_MM",
              help="Tip deflection at an insertion depth (with --probe-depth-mm: the shaft offset in that plane); repeat.")
@click.option("--probe-depth-mm", type=_MM, help="The observations are shaft offsets seen by a probe fixed at this depth, mm.")
@click.option("--flip-mm", "flips_mm", multiple=True, type=_MM, help="Insertion depth of a bevel flip already made, mm; repeat.")
@click.option("--current-depth-mm", type=_MM, help="Insertion depth now, mm (default: the deepest observation).")
@click.option("--target-depth-mm", type=_MM, required=True, help="Depth of the target, mm.")
@click.option("--target-offset-mm", type=_MM, default=0.0, show_default=True, help="Lateral offset wanted there, mm (0: on the axis).")
@click.option("--max-flips", type=Integer(1, MAX_FLIPS), default=1, show_default=True,
              help=f"At most this many new flips (1 … {MAX_FLIPS}).")
@click.option("--min-spacing-mm", type=Number(nonneg=True, unit="mm"), default=10.0, show_default=True,
              help="Least distance between flips, mm.")
@click.option("--tip-offset-mm", type=FLOAT, help="Measured tip deflection now, mm: the path is shifted through it.")
@click.option("--model", "model_name", type=click.Choice(sorted(MODELS)), default="path-memory", show_default=True,
              help="Needle model the plan is made with (path-memory: the shaft stays in its cut; nonholonomic: constant curvature).")
@click.option("--layers", type=click.Choice(["one", "two"]), default="one", show_default=True,
              help="path-memory only: one foundation modulus, or two layers (k above and below a boundary depth; "
                   "kept as one layer unless the fit is better by BIC).")
@click.option("--boundary-mm", type=_MM, help="With --layers two: the layer boundary's tissue depth, mm (default: searched).")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
def plan_cmd(tip_load_n, observe, probe_depth_mm, flips_mm, current_depth_mm, target_depth_mm, target_offset_mm,
             max_flips, min_spacing_mm, tip_offset_mm, model_name, layers, boundary_mm, as_json, **needle_opts):
    """Flip depths that bring the tip to a target offset at a target depth (docs/steering.md)."""
    needle = build_needle(**needle_opts)
    obs = np.array([parse_pair("--observe", t, what="DEPTH_MM:OFFSET_MM, e.g. 40:0.9") for t in observe]) / 1e3
    model = MODELS[model_name](needle, flips=tuple(float(v) for v in np.asarray(flips_mm, dtype=float) / 1e3))
    plane = None if probe_depth_mm is None else probe_depth_mm / 1e3
    ident = _identify(model, tip_load_n, obs, plane, layers, boundary_mm)
    current = float(obs[:, 0].max()) if current_depth_mm is None else current_depth_mm / 1e3
    tip = None if tip_offset_mm is None else tip_offset_mm / 1e3
    p = _said(lambda: plan(ident, current_depth=current, target_depth=target_depth_mm / 1e3, target_offset=target_offset_mm / 1e3,
              max_flips=max_flips, min_spacing=min_spacing_mm / 1e3, tip_offset=tip))
    moduli = _moduli(ident)
    curvature = _curvature(model, tip_load_n, moduli[-1][1])
    if as_json:
        emit_json({
            "model": model_name, "foundation_modulus_n_per_m2": float(f"{ident.k0:.6g}"),
            "layers": [{"from_mm": round(top * 1e3, 4), "foundation_modulus_n_per_m2": float(f"{k:.6g}")}
                       for top, k in moduli],
            "curvature_per_m": round(curvature, 6), "fit_converged": ident.converged,
            "made_flips_mm": [round(v * 1e3, 4) for v in p.made_flips],
            "flips_mm": [round(v * 1e3, 4) for v in p.flips],
            "current_depth_mm": round(p.current_depth * 1e3, 4), "target_depth_mm": round(p.target_depth * 1e3, 4),
            "target_offset_mm": round(p.target_offset * 1e3, 4),
            "predicted_offset_mm": round(p.predicted_offset * 1e3, 4), "miss_mm": round(p.miss * 1e3, 4),
            "band_mm": [round(v * 1e3, 4) for v in p.band], "plan_ms": round(p.time_s * 1e3, 3),
        })
        return
    table = Table(title=f"Bevel flips ({model_name} model)")
    table.add_column("quantity")
    table.add_column("value", justify="right")
    for top, k in moduli:
        table.add_row("foundation modulus k" + (f" below {top * 1e3:.1f} mm" if top > 0 else ""), f"{k:.4g} N/m²")
    table.add_row("path curvature deep in the tissue", f"{curvature:.4g} 1/m")
    if p.made_flips:
        table.add_row("flips made at", ", ".join(f"{v * 1e3:.1f}" for v in p.made_flips) + " mm")
    table.add_row("flip the bevel at", ", ".join(f"{v * 1e3:.2f}" for v in p.flips) + " mm" if p.flips else "no flip needed")
    table.add_row(f"predicted offset at {p.target_depth * 1e3:g} mm", f"{p.predicted_offset * 1e3:.3f} mm")
    table.add_row("miss", f"{p.miss * 1e3:.3f} mm")
    table.add_row(f"reachable offsets (<= {p.max_flips} flip(s))", f"{p.band[0] * 1e3:.3f} … {p.band[1] * 1e3:.3f} mm")
    Console().print(table)


def _identify(model, q, obs, plane, layers, boundary_mm):
    """The fit of ``--layers``: :func:`identify_path`, or :func:`identify_layered_path` (boundary given or searched)."""
    if layers == "one":
        if boundary_mm is not None:
            raise click.UsageError("--boundary-mm needs --layers two (got --layers one)")
        return _said(lambda: identify_path(model, q, obs, plane_depth=plane))
    if not isinstance(model, PathMemoryModel):
        raise click.UsageError("--layers two needs --model path-memory (got --model nonholonomic)")
    boundary = None if boundary_mm is None else boundary_mm / 1e3
    return _said(lambda: identify_layered_path(model, q, obs, plane_depth=plane, boundary=boundary))


def _moduli(ident) -> list[tuple[float, float]]:
    """(top depth, m; foundation modulus, N/m²) of each layer of the fitted model, the first from 0."""
    boundary = getattr(ident.model, "boundary", None)
    if boundary is None or ident.k1_given:
        return [(0.0, ident.k0)]
    return list(zip((0.0, boundary), ident.model.moduli(ident.k0, ident.k1), strict=True))


def _curvature(model, q: float, k: float) -> float:
    if isinstance(model, NonholonomicModel):
        return model.curvature(q, k)
    return model.steady_curvature(q, k)


def register(group: click.Group) -> None:
    """Add ``plan`` to ``group``."""
    group.add_command(plan_cmd)
