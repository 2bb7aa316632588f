"""``nightbench leaderboard add|show|export``: a thin click layer over :mod:`nightbench.leaderboard`."""

from __future__ import annotations

from pathlib import Path

import click

from nightbench.leaderboard.board import BOARD_ENV, DEFAULT_BOARD, PUBLISHED_CHOICES, add_result, all_rows, select
from nightbench.leaderboard.render import FORMATS, render, render_text
from nightbench.metrics.core import METRIC_NAMES

_BOARD_HELP = f"Board file (CSV). Default: ${BOARD_ENV} if set, else ./{DEFAULT_BOARD}."


def _board_option(f):
    return click.option("--board", "board", type=click.Path(dir_okay=False, path_type=Path),
                        envvar=BOARD_ENV, default=DEFAULT_BOARD, show_default=True, help=_BOARD_HELP)(f)


def _filters(f):
    # click lists options in decorator order, so they are applied last-shown first
    f = click.option("--ci", is_flag=True, help="Show 95% bootstrap intervals of user rows.")(f)
    f = click.option("--published", default="all", show_default=True, type=click.Choice(PUBLISHED_CHOICES),
                     help="Reference rows from the RNW paper: every table, only Table 1 ('main'), or none.")(f)
    f = click.option("--by", default="abs_rel", show_default=True, type=click.Choice(METRIC_NAMES),
                     help="Metric to rank by (lower is better except a1/a2/a3).")(f)
    f = click.option("--protocol", "protocols", multiple=True,
                     help="Protocol name, e.g. rnw-robotcar@1 (an unversioned name matches every version). "
                          "Giving several asks for one ranking across them, which is refused.")(f)
    f = click.option("--dataset", "datasets", multiple=True,
                     help="Dataset name, e.g. rc-night. Giving several asks for one ranking across them, "
                          "which is refused.")(f)
    return f


def _selected(board: Path, datasets, protocols, published: str):
    df = select(all_rows(board, published), dataset=list(datasets), protocol=list(protocols))
    # One ranking is what the user asked for when naming several protocols or datasets explicitly.
    single = len(protocols) > 1 or len(datasets) > 1
    return df, single


@click.group()
def leaderboard() -> None:
    """Add results to a leaderboard, show it, export it. Rows are ranked only within one dataset and protocol."""


@leaderboard.command("add")
@click.argument("results", type=click.Path(path_type=Path))
@click.option("--method", required=True, help="Name shown on the board.")
@_board_option
@click.option("--replace", is_flag=True, help="Overwrite an existing row of the same method/results.")
def add(results: Path, method: str, board: Path, replace: bool) -> None:
    """Add RESULTS (results.json written by `nightbench eval`, or its directory) as METHOD."""
    row = add_result(results, method, board, replace=replace)
    click.echo(f"added '{row['method']}' to {board}: {row['dataset']} / {row['protocol']} "
               f"abs_rel={row['abs_rel']:.4f} rmse={row['rmse']:.4f} a1={row['a1']:.4f}")


@leaderboard.command("show")
@_board_option
@_filters
def show(board: Path, datasets, protocols, by: str, published: str, ci: bool) -> None:
    """Print each (dataset, protocol) board, user rows ranked, published rows as references."""
    df, single = _selected(board, datasets, protocols, published)
    click.echo(render_text(df, by=by, single=single, ci=ci), nl=False)


@leaderboard.command("export")
@_board_option
@_filters
@click.option("--format", "fmt", type=click.Choice(FORMATS), default="csv", show_default=True)
@click.option("--out", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Write here (atomically) instead of standard output.")
def export(board: Path, datasets, protocols, by: str, published: str, ci: bool, fmt: str, out: Path | None) -> None:
    """Export the selected boards as CSV, Markdown or a standalone HTML page."""
    from nightbench.io.atomic import write_text

    df, single = _selected(board, datasets, protocols, published)
    text = render(df, fmt, by=by, single=single, ci=ci)
    if out is None:
        click.echo(text, nl=False)
    else:
        write_text(out, text)
        click.echo(f"wrote {out}", err=True)
