"""``nightbench compare A/results.json B/results.json``: paired bootstrap, is B significantly better than A?"""

from __future__ import annotations

import click


@click.command("compare")
@click.argument("results_a", type=click.Path(path_type=str))
@click.argument("results_b", type=click.Path(path_type=str))
@click.option("--resamples", default=10000, show_default=True, type=click.IntRange(min=100),
              help="Bootstrap resamples.")
@click.option("--seed", default=0, show_default=True, type=int, help="Random seed (results are deterministic).")
@click.option("--out", "out_path", default=None, type=click.Path(dir_okay=False, path_type=str),
              help="Also write the comparison as JSON here.")
def compare(results_a, results_b, resamples, seed, out_path):
    """Compare two results of the same protocol, dataset and split, image by image."""
    from nightbench.io.atomic import write_json
    from nightbench.metrics.compare import compare_results, format_comparison

    c = compare_results(results_a, results_b, n_boot=resamples, seed=seed)
    click.echo(format_comparison(c))
    if out_path:
        write_json(out_path, c)
        click.echo(f"\nwrote {out_path}")
