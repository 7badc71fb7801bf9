"""``needlebend plan``: where to rotate the bevel 180° so that the tip reaches a target.

Identifies a path model (path-memory by default, or the nonholonomic
constant-curvature baseline) from the observations, then plans the flips with
:func:`needlebend.model.planning.plan`. :func:`register` adds the command to the
main ``needlebend`` group. mm on the command line, SI inside.
"""

from __future__ import annotations

import math

import click
import numpy as np
from rich.console import Console
from rich.table import Table

from ..model.nonholonomic import NonholonomicModel
from ..model.path_fit import identify_path
from ..model.path_memory import PathMemoryModel
from ..model.planning import MAX_FLIPS, plan
from .common import build_needle, emit_json, finite, needle_options

__all__ = ["register", "plan_cmd"]

MODELS = {"path-memory": PathMemoryModel, "nonholonomic": NonholonomicModel}


def _pair(text: str) -> tuple[float, float]:
    try:
        depth, value = (float(p) for p in text.split(":"))
    except ValueError:
        raise click.UsageError(f"--observe must be DEPTH_MM:OFFSET_MM, e.g. 40:0.9 (got {text!r})") from None
    if not (math.isfinite(depth) and math.isfinite(value)):
        raise click.UsageError(f"--observe must be finite (got {text!r})")
    return depth, value


@click.command("plan")
@needle_options
@click.option("--tip-load-n", type=float, required=True, help="Transverse tip load Q, N (> 0), before any flip.")
@click.option("--observe", "observe", multiple=True, required=True, metavar="DEPTH_MM:OFFSET_MM",
              help="Tip deflection at an insertion depth (with --probe-depth-mm: the shaft offset in that plane); repeat.")
@click.option("--probe-depth-mm", type=float, help="The observations are shaft offsets seen by a probe fixed at this depth, mm.")
@click.option("--flip-mm", "flips_mm", multiple=True, type=float, help="Insertion depth of a bevel flip already made, mm; repeat.")
@click.option("--current-depth-mm", type=float, help="Insertion depth now, mm (default: the deepest observation).")
@click.option("--target-depth-mm", type=float, required=True, help="Depth of the target, mm.")
@click.option("--target-offset-mm", type=float, default=0.0, show_default=True, help="Lateral offset wanted there, mm (0: on the axis).")
@click.option("--max-flips", type=int, default=1, show_default=True, help=f"At most this many new flips (1 … {MAX_FLIPS}).")
@click.option("--min-spacing-mm", type=float, default=10.0, show_default=True, help="Least distance between flips, mm.")
@click.option("--tip-offset-mm", type=float, help="Measured tip deflection now, mm: the path is shifted through it.")
@click.option("--model", "model_name", type=click.Choice(sorted(MODELS)), default="path-memory", show_default=True,
              help="Needle model the plan is made with (path-memory: the shaft stays in its cut; nonholonomic: constant curvature).")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
def plan_cmd(tip_load_n, observe, probe_depth_mm, flips_mm, current_depth_mm, target_depth_mm, target_offset_mm,
             max_flips, min_spacing_mm, tip_offset_mm, model_name, as_json, **needle_opts):
    """Flip depths that bring the tip to a target offset at a target depth (docs/steering.md)."""
    needle = build_needle(**needle_opts)
    q = finite("--tip-load-n", tip_load_n, positive=True)
    obs = np.array([_pair(t) for t in observe]) / 1e3
    model = MODELS[model_name](needle, flips=tuple(np.asarray(flips_mm, dtype=float) / 1e3))
    plane = None if probe_depth_mm is None else finite("--probe-depth-mm", probe_depth_mm) / 1e3
    ident = identify_path(model, q, obs, plane_depth=plane)
    current = float(obs[:, 0].max()) if current_depth_mm is None else finite("--current-depth-mm", current_depth_mm) / 1e3
    tip = None if tip_offset_mm is None else finite("--tip-offset-mm", tip_offset_mm) / 1e3
    p = plan(
        ident, current_depth=current, target_depth=finite("--target-depth-mm", target_depth_mm) / 1e3,
        target_offset=finite("--target-offset-mm", target_offset_mm) / 1e3, max_flips=max_flips,
        min_spacing=finite("--min-spacing-mm", min_spacing_mm) / 1e3, tip_offset=tip,
    )
    curvature = _curvature(model, q, ident.k0)
    if as_json:
        emit_json({
            "model": model_name, "foundation_modulus_n_per_m2": float(f"{ident.k0:.6g}"),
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
    table.add_row("foundation modulus k", f"{ident.k0:.4g} N/m²")
    table.add_row("path curvature deep in the tissue", f"{curvature:.4g} 1/m")
    if p.made_flips:
        table.add_row("flips made at", ", ".join(f"{v * 1e3:.1f}" for v in p.made_flips) + " mm")
    table.add_row("flip the bevel at", ", ".join(f"{v * 1e3:.2f}" for v in p.flips) + " mm" if p.flips else "no flip needed")
    table.add_row(f"predicted offset at {p.target_depth * 1e3:g} mm", f"{p.predicted_offset * 1e3:.3f} mm")
    table.add_row("miss", f"{p.miss * 1e3:.3f} mm")
    table.add_row(f"reachable offsets (<= {p.max_flips} flip(s))", f"{p.band[0] * 1e3:.3f} … {p.band[1] * 1e3:.3f} mm")
    Console().print(table)


def _curvature(model, q: float, k: float) -> float:
    if isinstance(model, NonholonomicModel):
        return model.curvature(q, k)
    return model.steady_curvature(q, k)


def register(group: click.Group) -> None:
    """Add ``plan`` to ``group``."""
    group.add_command(plan_cmd)
