"""CLI command ``sample``: write the small sample inputs the README's image commands use.

    needlebend sample DIR [--force] [--seed 1]

The files and what they show: :mod:`needlebend.samples`.
"""

from __future__ import annotations

import click

from .common import Integer, library, output_folder

__all__ = ["register", "sample_cmd"]


@click.command("sample")
@click.argument("folder", metavar="DIR")
@click.option("--seed", type=Integer(0), default=1, show_default=True, help="Seed of the random generator (speckle, noise).")
@click.option("--force", is_flag=True, help="Write into a folder that is not empty (replacing the sample files).")
def sample_cmd(folder, seed, force):
    """Write sample inputs into DIR: frames.mha (transverse ultrasound, for track-us) and cam.png (camera, for segment).

    Both are synthetic (the project's image generators, with known truth): they show how the commands are
    called, e.g. `needlebend track-us DIR/frames.mha --pixel-spacing-mm 0.1` and
    `needlebend segment DIR/cam.png --mm-per-px 0.2 --entry-px 60,200 --inserted-length-mm 80`.
    """
    from ..samples import write_samples

    out = output_folder("DIR", folder, force)
    files = library(lambda: write_samples(out, force=True, seed=seed))
    n = len(files.depths)
    click.echo(f"{files.frames}: {n} transverse ultrasound frames, 0.1 mm pixels, "
               f"depth {files.depths[0] * 1e3:g} to {files.depths[-1] * 1e3:g} mm (PLUS sequence metafile)")
    click.echo(f"{files.camera}: a camera image of the needle, 0.2 mm per pixel, entry at (60, 200) px, 80 mm inserted")


def register(group: click.Group) -> None:
    """Add ``sample`` to the main command group."""
    group.add_command(sample_cmd)
