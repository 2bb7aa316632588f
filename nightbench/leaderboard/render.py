"""Render ranked boards as text (terminal), CSV, Markdown or HTML. pandas builds every table."""

from __future__ import annotations

import html
import json

import pandas as pd

from nightbench.leaderboard.board import ALL_GROUP, boards, data_label
from nightbench.leaderboard.published import REAL_BENCHMARKS
from nightbench.metrics.core import METRIC_LABELS, METRIC_NAMES, PAPER_METRICS

FORMATS = ("csv", "md", "html")
PUBLISHED_NOTE = ("Rows marked 'published' are the numbers their authors reported (the RNW paper, Wang et al., ICCV "
                  "2021; the STEPS release's README), measured on the real RobotCar-Night / nuScenes-Night test sets; "
                  "they are references, not re-run and not ranked. Ranks compare user rows on the same dataset "
                  "content (sha256), protocol and condition group only.")


def display_frame(board: pd.DataFrame, ci: bool = False, digits: int = 4) -> pd.DataFrame:
    """The human-facing columns of one ranked board: rank, method, source, metrics (+ CI), data, table/note."""
    metrics = list(PAPER_METRICS)
    metrics += [m for m in METRIC_NAMES if m not in PAPER_METRICS and board[m].notna().any()]
    out = pd.DataFrame({
        "rank": [("ref" if s == "published" else "" if pd.isna(r) else str(int(r)))
                 for r, s in zip(board["rank"], board["source"])],
        "method": board["method"].astype(str),
        "source": board["source"].astype(str),
    })
    for m in metrics:
        cells = []
        for _, row in board.iterrows():
            v = row[m]
            d = digits  # published rows keep the decimals the paper prints
            if row["source"] == "published" and not pd.isna(row.get("digits", float("nan"))):
                d = int(row["digits"])
            text = "" if pd.isna(v) else f"{v:.{d}f}"
            if ci and text and row["source"] == "user":
                lo_hi = _ci(row, m)
                if lo_hi is not None:
                    text += f" [{lo_hi[0]:.{digits}f}, {lo_hi[1]:.{digits}f}]"
            cells.append(text)
        out[METRIC_LABELS[m]] = cells
    out["data"] = [data_label(r) for _, r in board.iterrows()]
    out["reference"] = [_reference(r) for _, r in board.iterrows()]
    return out


def _ci(row: pd.Series, metric: str) -> tuple[float, float] | None:
    try:
        ci = json.loads(row.get("ci95") or "{}")
    except (TypeError, json.JSONDecodeError):
        return None
    v = ci.get(metric)
    return (float(v[0]), float(v[1])) if isinstance(v, (list, tuple)) and len(v) == 2 else None


def _reference(row: pd.Series) -> str:
    if row["source"] == "published":
        note = f"; {row['note']}" if isinstance(row.get("note"), str) and row["note"] else ""
        return f"{row['table']} as '{row['label']}'{note}"
    return f"{row.get('images', '')} images, nightbench {row.get('nightbench_version', '')}"


def _title(key: tuple[str, str, str]) -> str:
    dataset, protocol, group = key
    return f"{dataset} / {protocol}" + ("" if group == ALL_GROUP else f" / {group} images")


def render_text(df: pd.DataFrame, by: str = "abs_rel", single: bool = False, ci: bool = False) -> str:
    """Each board as an aligned text table under a ``dataset / protocol`` heading."""
    parts = []
    for key, board in boards(df, by, single):
        frame = display_frame(board, ci)
        for col in ("method", "data", "reference"):  # text columns read better left-aligned
            frame[col] = frame[col].str.ljust(max(len(col), frame[col].str.len().max()))
        table = frame.to_string(index=False)
        parts.append(f"== {_title(key)} (ranked by {by}) ==\n{table}")
    if not parts:
        return "no leaderboard rows match"
    if (df["source"] == "published").any():
        parts.append(PUBLISHED_NOTE)
    return "\n\n".join(parts) + "\n"


def render_csv(df: pd.DataFrame, by: str = "abs_rel", single: bool = False) -> str:
    """Machine-readable export: every stored column plus rank and the data label, one row per result."""
    frames = []
    for _, board in boards(df, by, single):
        b = board.copy()
        b["data"] = [data_label(r) for _, r in b.iterrows()]
        frames.append(b)
    if not frames:
        return ""
    out = pd.concat(frames, ignore_index=True)
    cols = ["dataset", "protocol", "group", "rank", "method", "source", *METRIC_NAMES, "data", "manifest_hash", "ci95",
            "images", "split", "nightbench_version", "results_path", "results_sha256", "predictions_sha256", "citation",
            "table", "note"]
    return out.reindex(columns=cols).to_csv(index=False, lineterminator="\n")


def _md_table(frame: pd.DataFrame) -> str:
    def esc(x) -> str:
        return str(x).replace("|", "\\|").replace("\n", " ")
    head = "| " + " | ".join(esc(c) for c in frame.columns) + " |"
    sep = "|" + "|".join("---" for _ in frame.columns) + "|"
    rows = ["| " + " | ".join(esc(v) for v in r) + " |" for r in frame.itertuples(index=False)]
    return "\n".join([head, sep, *rows])


def render_md(df: pd.DataFrame, by: str = "abs_rel", single: bool = False, ci: bool = False) -> str:
    """Markdown: one section and pipe table per board, then the note on published rows."""
    parts = [f"## {_title(key)}\n\nRanked by {by}.\n\n{_md_table(display_frame(board, ci))}"
             for key, board in boards(df, by, single)]
    if (df["source"] == "published").any():
        parts.append(f"_{PUBLISHED_NOTE}_")
    return "# nightbench leaderboard\n\n" + "\n\n".join(parts) + "\n"


def html_tables(df: pd.DataFrame, by: str = "abs_rel", single: bool = False, ci: bool = False,
                highlight_sha256: str | None = None) -> str:
    """HTML fragment (no page wrapper): one ``<table>`` per board; published rows carry class ``published`` and the
    row of ``highlight_sha256`` (a results.json hash) class ``this``. The report embeds this fragment;
    :func:`render_html` wraps it into a page."""
    parts = []
    for key, board in boards(df, by, single):
        frame = display_frame(board, ci)
        this = [bool(highlight_sha256) and r == highlight_sha256 for r in board["results_sha256"].fillna("")]
        body = _html_table(frame, this)
        parts.append(f"<h3>{html.escape(_title(key))} <small>(ranked by {html.escape(by)})</small></h3>\n{body}")
    if not parts:
        return "<p>No leaderboard rows match.</p>"
    if (df["source"] == "published").any():
        parts.append(f'<p class="note">{html.escape(PUBLISHED_NOTE)}</p>')
    return "\n".join(parts)


def _html_table(frame: pd.DataFrame, this: list[bool] | None = None) -> str:
    """A ``<table class="leaderboard">``; published rows get class ``published``, rows flagged in ``this`` ``this``."""
    head = "".join(f"<th>{html.escape(str(c))}</th>" for c in frame.columns)
    rows = []
    for k, rec in enumerate(frame.itertuples(index=False)):
        cls = ' class="published"' if rec.source == "published" else ""
        if this is not None and this[k]:
            cls = ' class="this"'
        cells = "".join(f"<td>{html.escape(str(v))}</td>" for v in rec)
        rows.append(f"<tr{cls}>{cells}</tr>")
    return f'<table class="leaderboard">\n<thead><tr>{head}</tr></thead>\n<tbody>\n' + "\n".join(rows) + \
        "\n</tbody></table>"


LEADERBOARD_CSS = """
body{font-family:system-ui,sans-serif;margin:1.5em;color:#222}
table.leaderboard{border-collapse:collapse;margin:0.5em 0 1.5em 0;font-size:13px}
table.leaderboard th,table.leaderboard td{padding:3px 8px;border-bottom:1px solid #ddd;text-align:right}
table.leaderboard td:nth-child(2),table.leaderboard td:nth-child(3),table.leaderboard td:last-child,
table.leaderboard td:nth-last-child(2){text-align:left}
table.leaderboard tr.published td{color:#666;font-style:italic;background:#f6f6f6}
table.leaderboard tr.this td{font-weight:bold;background:#fff3c4}
p.note{color:#555;font-size:12px;max-width:60em}
"""


def render_html(df: pd.DataFrame, by: str = "abs_rel", single: bool = False, ci: bool = False) -> str:
    """A standalone HTML page holding every selected board."""
    return ("<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>nightbench leaderboard</title>"
            f"<style>{LEADERBOARD_CSS}</style></head><body>\n<h1>nightbench leaderboard</h1>\n"
            f"{html_tables(df, by, single, ci)}\n</body></html>\n")


def render(df: pd.DataFrame, fmt: str, by: str = "abs_rel", single: bool = False, ci: bool = False) -> str:
    """Dispatch on ``fmt`` (csv, md, html)."""
    if fmt == "csv":
        return render_csv(df, by, single)
    if fmt == "md":
        return render_md(df, by, single, ci)
    if fmt == "html":
        return render_html(df, by, single, ci)
    raise ValueError(f"unknown format {fmt!r} (choose {', '.join(FORMATS)})")


__all__ = ["FORMATS", "PUBLISHED_NOTE", "REAL_BENCHMARKS", "display_frame", "html_tables", "render", "render_csv",
           "render_html", "render_md", "render_text"]
