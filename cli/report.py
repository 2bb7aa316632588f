"""``nightbench report``: a thin click layer over :func:`nightbench.report.html.build_report`."""

from __future__ import annotations

from pathlib import Path

import click

from nightbench.leaderboard.board import BOARD_ENV, DEFAULT_BOARD


@click.command("report")
@click.argument("results_dir", type=click.Path(path_type=Path))
@click.option("--dataset", "dataset_dir", type=click.Path(path_type=Path), default=None,
              help="Dataset the result was scored on (default: the root recorded in results.json).")
@click.option("--pred", type=click.Path(path_type=Path), default=None,
              help="Predictions that were scored (default: the path recorded in results.json).")
@click.option("--out", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="HTML file to write (default: RESULTS_DIR/report.html).")
@click.option("--board", type=click.Path(dir_okay=False, path_type=Path), envvar=BOARD_ENV, default=DEFAULT_BOARD,
              show_default=True, help=f"Leaderboard file to show (default ${BOARD_ENV} or ./{DEFAULT_BOARD}).")
@click.option("--quiet", is_flag=True, help="No progress bar.")
def report(results_dir: Path, dataset_dir: Path | None, pred: Path | None, out: Path | None, board: Path,
           quiet: bool) -> None:
    """Write a self-contained HTML report for RESULTS_DIR (results.json + per_image.csv of `nightbench eval`)."""
    from nightbench.report.html import build_report

    path = build_report(results_dir, dataset_dir=dataset_dir, pred=pred, out=out, board=board, progress=not quiet)
    click.echo(f"wrote {path}")
