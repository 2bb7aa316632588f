"""Leaderboards: user results beside the published rows, ranked per (dataset, protocol, condition group).

Results are read through their owner, :mod:`nightbench.metrics.results`.
- :mod:`.published`: the paper's numbers shipped as package data.
- :mod:`.board`: the board file, adding rows, selection and the ranking rule.
- :mod:`.render`: text, CSV, Markdown and HTML output.
"""

from nightbench.leaderboard.board import add_result, all_rows, boards, default_board_path, load_board, rank, select
from nightbench.leaderboard.published import published_rows
from nightbench.leaderboard.render import render, render_text

__all__ = ["add_result", "all_rows", "boards", "default_board_path", "load_board", "published_rows", "rank",
           "render", "render_text", "select"]
