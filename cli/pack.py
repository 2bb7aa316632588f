"""``nightbench pack``: write the sparse GT pack of a dataset's test splits (over nightbench.metrics.pack)."""

from __future__ import annotations

import click


@click.command("pack")
@click.argument("dataset", type=click.Path(file_okay=False))
@click.option("--out", type=click.Path(file_okay=False), default=None,
              help="Folder for the pack files (default: the dataset's own folder); eval then needs --pack OUT.")
@click.option("--split", "splits", multiple=True, help="Split to pack (repeatable; default: every test split).")
@click.option("--workers", type=click.IntRange(min=1), default=1, show_default=True,
              help="Processes reading GT files and decoding images.")
@click.option("--quiet", is_flag=True, help="No progress bar.")
def pack(dataset, out, splits, workers, quiet) -> None:
    """Write DATASET's GT pack (gt_pack_<split>.npz: the non-zero GT pixels, file hashes and image luminance of
    every test frame), which eval reads instead of every dense GT map."""
    from nightbench.metrics.pack import pack_dataset

    for p in pack_dataset(dataset, out, list(splits) or None, workers=workers, progress=not quiet):
        click.echo(f"wrote {p} ({p.stat().st_size / 1e6:.1f} MB)")
