"""``nightbench manifest DIR --out FILE``: a shareable manifest of a dataset (paths, sizes, SHA-256; no data)."""

from __future__ import annotations

import click


@click.command("manifest")
@click.argument("dataset_dir", type=click.Path(file_okay=False, path_type=str))
@click.option("--out", "out_file", required=True, type=click.Path(dir_okay=False, path_type=str),
              help="Manifest file to write (JSON: paths, sizes, SHA-256, identity, build parameters; no data).")
@click.option("--workers", default=1, show_default=True, type=click.IntRange(min=1), help="Hashing processes.")
@click.option("--quiet", is_flag=True, help="No progress bar.")
def manifest(dataset_dir, out_file, workers, quiet):
    """Write a shareable manifest of a dataset, to prove byte-identity without sharing data."""
    from nightbench.datasets.integrity import write_manifest

    obj = write_manifest(dataset_dir, out_file, workers=workers, progress=not quiet)
    click.echo(f"wrote {out_file}: {len(obj['files'])} file(s), dataset {obj['dataset']['name']} "
               f"manifest {obj['dataset']['manifest_hash'][:12]}")
