"""``nightbench splits``: import the split files published with RNW into nightbench's split format."""

from __future__ import annotations

from pathlib import Path

import click


@click.group()
def splits() -> None:
    """Import and convert published split files."""


@splits.command("import-rnw")
@click.argument("rnw_split_dir", type=click.Path(file_okay=False, path_type=Path))
@click.option("--out", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="Directory for the converted splits (robotcar/<sequence>/, nuscenes/, splits.json).")
@click.option("--force", is_flag=True, help="Redo an import already in OUT.")
def import_rnw(rnw_split_dir: Path, out: Path, force: bool) -> None:
    """Convert RNW_SPLIT_DIR (robotcar/<sequence>/{train,test}_split.txt, nuscenes/*_split.txt)."""
    from nightbench.datasets.splits import import_rnw as run

    meta = run(rnw_split_dir, out, force=force)
    for key, n in sorted(meta["counts"].items()):
        click.echo(f"{key}: {n}")
    click.echo(f"wrote {out}/splits.json ({len(meta['sources'])} source files)")
