"""``nightbench verify DIR [--manifest FILE]``: a dataset's files against its build manifest or a shared one."""

from __future__ import annotations

import sys

import click

LISTED = 20  # differences printed per kind


@click.command("verify")
@click.argument("dataset_dir", type=click.Path(file_okay=False, path_type=str))
@click.option("--manifest", "manifest_file", default=None, type=click.Path(dir_okay=False, path_type=str),
              help="A manifest written by `nightbench manifest` (default: the dataset's own build manifest).")
@click.option("--workers", default=1, show_default=True, type=click.IntRange(min=1), help="Hashing processes.")
@click.option("--quiet", is_flag=True, help="No progress bar.")
def verify(dataset_dir, manifest_file, workers, quiet):
    """Check every file of a dataset against its manifest; exit 0 only when all match."""
    from nightbench.datasets.integrity import verify_dataset

    dataset, diff = verify_dataset(dataset_dir, manifest_file, workers=workers, progress=not quiet)
    against = manifest_file or "its build manifest"
    if diff.ok:
        click.echo(f"ok: {dataset.root}: all {diff.checked} file(s) match {against}")
        return
    for kind, items in (("changed", diff.changed), ("missing", diff.missing), ("not in the manifest", diff.extra)):
        for rel in items[:LISTED]:
            click.echo(f"{kind}: {rel}")
        if len(items) > LISTED:
            click.echo(f"{kind}: ... and {len(items) - LISTED} more")
    click.echo(f"error: {dataset.root}: differs from {against} ({diff.summary()})", err=True)
    sys.exit(1)
