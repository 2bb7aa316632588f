"""``nightbench show gt``: a thin click layer over :func:`nightbench.report.show.show_gt`."""

from __future__ import annotations

from pathlib import Path

import click


@click.group("show")
def show() -> None:
    """Draw ground truth over images and export GT point clouds, for checking GT by eye."""


@show.command("gt")
@click.argument("dataset_dir", type=click.Path(path_type=Path))
@click.argument("frame_id")
@click.option("--out", type=click.Path(dir_okay=False, path_type=Path), required=True,
              help="PNG (or JPEG) of the GT points over the image.")
@click.option("--ply", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Also write the GT back-projected into a coloured camera-frame point cloud (PLY, metres).")
@click.option("--radius", type=int, default=1, show_default=True, help="Draw each GT point as a (2r+1)^2 square.")
def gt(dataset_dir: Path, frame_id: str, out: Path, ply: Path | None, radius: int) -> None:
    """GT of frame FRAME_ID of DATASET_DIR over its image (colours: the dataset kind's fixed depth map)."""
    from nightbench.report.show import show_gt

    s = show_gt(dataset_dir, frame_id, out, ply=ply, radius=radius)
    rng = "" if s["depth_min"] is None else f", depth {s['depth_min']:.2f}-{s['depth_max']:.2f} m"
    click.echo(f"wrote {s['out']}: {s['points']} GT points{rng} (colours {s['colour_range_m'][0]:g}-"
               f"{s['colour_range_m'][1]:g} m)" + (f"; cloud {s['ply']}" if s["ply"] else ""))
