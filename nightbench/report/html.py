"""``nightbench report``: one self-contained HTML page for one result (every image embedded as base64).

Contents: dataset identity and hashes, the protocol, the metrics with 95 % CIs, the best / median / worst frames by
AbsRel (input, MCIE-enhanced input, colourised prediction, GT points over the image, per-pixel error), plots of error
by depth range, by darkness and the per-image AbsRel distribution, the breakdown tables, and the leaderboard of
that dataset and protocol (user rows of the board file beside the paper's published rows).
"""

from __future__ import annotations

import base64
import html
import math
from pathlib import Path

import numpy as np
from tqdm import tqdm

from nightbench import __version__
from nightbench.datasets.dataset import open_dataset
from nightbench.errors import NightbenchError
from nightbench.io.atomic import write_text
from nightbench.io.hashing import sha256_file
from nightbench.leaderboard.board import all_rows, default_board_path, select
from nightbench.leaderboard.render import LEADERBOARD_CSS, html_tables
from nightbench.metrics.core import HIGHER_IS_BETTER, METRIC_LABELS, METRIC_NAMES, PAPER_METRICS
from nightbench.metrics.results import Results, read_results
from nightbench.report.colorize import DEPTH_CMAP, ERROR_CMAP, ERROR_RANGE, colorbar, depth_range
from nightbench.report.frames import DEFAULT_SIGMA, MCIE_SIGMA, FramePanels, frame_panels, select_samples
from nightbench.report.plots import plot_abs_rel_distribution, plot_bins

REPORT_NAME = "report.html"
PANEL_CSS_WIDTH = 236  # px on the page (5 panels fit a 1280 px window); images are embedded at frames.DISPLAY_WIDTH

CSS = LEADERBOARD_CSS + """
h1{font-size:22px;margin-bottom:0.2em} h2{font-size:17px;margin-top:1.6em;border-bottom:2px solid #1f4e79}
table.info td,table.info th{padding:2px 10px 2px 0;text-align:left;vertical-align:top;font-size:13px}
table.metrics{border-collapse:collapse;font-size:14px}
table.metrics th{background:#1f4e79;color:#fff;padding:5px 12px}
table.metrics td{padding:4px 12px;border-bottom:1px solid #ccc;text-align:right}
table.metrics td:first-child{text-align:left}
code{font-size:12px;word-break:break-all}
div.frame{margin:0.8em 0 1.4em 0}
div.panels{display:flex;gap:6px;flex-wrap:nowrap}
figure{margin:0;flex:none;width:PANELpx} figure img{width:PANELpx;display:block}
figcaption{font-size:11px;color:#444;margin-top:2px}
div.legend{display:flex;gap:2em;font-size:11px;color:#444;align-items:center;margin:0.3em 0}
div.legend img{height:10px;width:200px;vertical-align:middle;margin:0 4px}
div.plots{display:flex;gap:10px;flex-wrap:wrap} div.plots img{width:400px}
p.warn{color:#a33;font-weight:bold}
""".replace("PANEL", str(PANEL_CSS_WIDTH))


def _b64(data: bytes, mime: str) -> str:
    return f"data:{mime};base64,{base64.b64encode(data).decode('ascii')}"


def _img_tag(rgb: np.ndarray, alt: str, fmt: str = ".png", cls: str = "") -> str:
    """An <img> holding ``rgb`` (H, W, 3 uint8) encoded as PNG (exact colours) or JPEG (photos)."""
    import cv2

    params = [cv2.IMWRITE_JPEG_QUALITY, 90] if fmt == ".jpg" else [cv2.IMWRITE_PNG_COMPRESSION, 6]
    ok, enc = cv2.imencode(fmt, cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2BGR), params)
    if not ok:
        raise NightbenchError(f"cannot encode image '{alt}'")
    mime = "image/jpeg" if fmt == ".jpg" else "image/png"
    c = f' class="{cls}"' if cls else ""
    return f'<img{c} alt="{html.escape(alt)}" src="{_b64(enc.tobytes(), mime)}">'


def _e(x) -> str:
    return html.escape(str(x))


def _fmt(v, digits: int = 4) -> str:
    return "–" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:.{digits}f}"


def _info_table(rows: list[tuple[str, str]]) -> str:
    body = "".join(f"<tr><th>{_e(k)}</th><td>{v}</td></tr>" for k, v in rows)
    return f'<table class="info">{body}</table>'


def _metrics_table(res: Results) -> str:
    head = "<tr><th>metric</th><th>value</th><th>95% CI</th><th>better</th></tr>"
    rows = []
    for m in METRIC_NAMES:
        if m not in res.metrics:
            continue
        ci = res.ci95.get(m)
        ci_text = f"[{_fmt(ci[0])}, {_fmt(ci[1])}]" if ci else "–"
        better = "higher" if m in HIGHER_IS_BETTER else "lower"
        rows.append(f"<tr><td>{_e(METRIC_LABELS[m])} <code>{m}</code></td><td>{_fmt(res.metrics[m])}</td>"
                    f"<td>{ci_text}</td><td>{better}</td></tr>")
    return f'<table class="metrics" id="metrics">{head}{"".join(rows)}</table>'


def _groups_table(groups: dict[str, dict]) -> str:
    """The per-condition-group means (md4all's table), or "" without groups."""
    if not groups:
        return ""
    head = "<tr><th>group</th><th>images</th>" + "".join(f"<th>{c}</th>" for c in PAPER_METRICS) + "</tr>"
    rows = [f"<tr><td>{_e(name)}</td><td>{g['images']}</td>"
            + "".join(f"<td>{_fmt(g.get(c))}</td>" for c in PAPER_METRICS) + "</tr>" for name, g in groups.items()]
    return f'<h3>By condition group</h3><table class="metrics" id="groups">{head}{"".join(rows)}</table>'


def _breakdown_table(bins: list[dict], first: str) -> str:
    cols = PAPER_METRICS[:5]
    head = f"<tr><th>{_e(first)}</th><th>images</th>" + "".join(f"<th>{c}</th>" for c in cols) + "</tr>"
    rows = []
    for b in bins:
        vals = "".join(f"<td>{_fmt(b['metrics'][c]) if b.get('metrics') else '–'}</td>" for c in cols)
        rows.append(f"<tr><td>{_e(b['label'])}</td><td>{b['images']}</td>{vals}</tr>")
    return f'<table class="metrics">{head}{"".join(rows)}</table>'


def _frame_html(p: FramePanels, kind: str, scaling: str) -> str:
    near, far = depth_range(kind)
    sigma = MCIE_SIGMA.get(kind, DEFAULT_SIGMA)
    figs = [
        (p.image, "input image (protocol crop)", ".jpg"),
        (p.enhanced, f"MCIE-enhanced (sigma={sigma:g})", ".jpg"),
        (p.depth, f"prediction x{p.scale:.3f} ({scaling} scaling), {DEPTH_CMAP} log depth {near:g}-{far:g} m",
         ".png"),
        (p.gt_overlay, f"GT points over the image ({p.valid_pixels} valid pixels)", ".png"),
        (p.error, f"per-pixel AbsRel, {ERROR_CMAP} {ERROR_RANGE[0]:g}-{ERROR_RANGE[1]:g}", ".png"),
    ]
    panels = "".join(f'<figure>{_img_tag(img, cap, fmt, cls="panel")}<figcaption>{_e(cap)}</figcaption></figure>'
                     for img, cap, fmt in figs)
    return (f'<div class="frame" id="frame-{_e(p.role)}"><h3>{_e(p.role)}: <code>{_e(p.frame_id)}</code> — '
            f"AbsRel {p.abs_rel:.4f}</h3><div class=\"panels\">{panels}</div></div>")


def _legend(kind: str) -> str:
    near, far = depth_range(kind)
    return ('<div class="legend">'
            f'<span>depth: {near:g} m (near){_img_tag(colorbar(DEPTH_CMAP)[:, ::-1], "depth colour bar")}'
            f"{far:g} m (far), fixed for every {kind} report</span>"
            f'<span>error: AbsRel {ERROR_RANGE[0]:g}{_img_tag(colorbar(ERROR_CMAP), "error colour bar")}'
            f"&ge;{ERROR_RANGE[1]:g}</span></div>")


def build_report(results_dir: str | Path, dataset_dir: str | Path | None = None, pred: str | Path | None = None,
                 out: str | Path | None = None, board: str | Path | None = None, progress: bool = True) -> Path:
    """Write the report for ``results_dir`` (holding results.json + per_image.csv); returns the HTML path.

    ``dataset_dir`` / ``pred`` default to the paths recorded in results.json; the dataset must have the content
    (manifest hash) that was scored. ``out`` defaults to RESULTS_DIR/report.html, ``board`` to the default board
    file (``$NIGHTBENCH_BOARD`` or ./leaderboard.csv; a missing board shows only the published rows).
    """
    from nightbench.predictors.files import ORDERS, as_2d_prediction, load_entry, open_predictions

    res = read_results(results_dir)
    per_image = res.per_image()
    ds_info, protocol = res.dataset, res.protocol
    dataset_dir = Path(dataset_dir) if dataset_dir is not None else Path(ds_info.get("root", ""))
    if not dataset_dir.is_dir():
        raise NightbenchError("dataset directory of this result not found (pass --dataset DIR)", dataset_dir)
    dataset = open_dataset(dataset_dir)
    if dataset.manifest_hash != ds_info["manifest_hash"]:
        raise NightbenchError(f"dataset content (manifest {dataset.manifest_hash[:12]}) differs from the one scored "
                              f"({ds_info['manifest_hash'][:12]}); pass the dataset the result was computed on",
                              dataset_dir)
    pred_path = Path(pred) if pred is not None else Path(res.predictions.get("path", ""))
    pred_type = res.predictions.get("type", "depth")
    order = res.predictions.get("order")
    pset = open_predictions(pred_path, dataset.split_ids(res.split), order if order in ORDERS else protocol.pred_order)
    entries = {e.frame_id: e for e in pset.entries}

    panels = []
    for role, fid in tqdm(select_samples(per_image), desc="report frames", unit="frame", disable=not progress):
        arr, _ = load_entry(entries[fid])
        arr = as_2d_prediction(arr, fid, entries[fid].path)
        panels.append(frame_panels(dataset, role, fid, arr, protocol, per_image.by_id[fid].metrics["abs_rel"],
                                   pred_type))

    board_path = Path(board) if board is not None else default_board_path()
    lb = select(all_rows(board_path, published="all"), dataset=ds_info["name"], protocol=res.protocol_id)
    results_sha = sha256_file(res.path)
    out_path = Path(out) if out is not None else res.out_dir / REPORT_NAME
    page = _page(res, results_sha, dataset, pred_path, pred_type, per_image, panels, lb, board_path)
    write_text(out_path, page)
    return out_path


def _page(res: Results, results_sha, dataset, pred_path, pred_type, per_image, panels, lb, board_path) -> str:
    """The whole HTML page: summary, metrics, frames, plots, breakdowns, protocol and leaderboard."""
    ds_info, proto = res.dataset, res.protocol_definition
    kind = dataset.kind
    title = f"nightbench report — {ds_info['name']} / {proto['name']}"
    summary = _summary_table(res, results_sha, dataset, pred_path, pred_type)
    warn = _excluded_warning(res)
    scaling = str(proto.get("scaling", ""))
    frames_html = "".join(_frame_html(p, kind, scaling) for p in panels) or "<p>No scored image to show.</p>"
    plots_html = _plots_html(res, per_image)
    lb_html = html_tables(lb, highlight_sha256=results_sha) if len(lb) else \
        "<p>No leaderboard rows for this dataset and protocol.</p>"
    board_note = _board_note(board_path)
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{_e(title)}</title><style>{CSS}</style></head>
<body>
<h1>{_e(title)}</h1>
{summary}
<h2>Metrics</h2>
{_metrics_table(res)}
<p class="note">Per-image metrics averaged over images; intervals: 95 % bootstrap over images.</p>
{_groups_table(res.groups)}
{warn}
<h2>Frames: best, median and worst by AbsRel</h2>
{_legend(kind)}
{frames_html}
<h2>Plots</h2>
<div class="plots">{plots_html}</div>
<h2>Breakdowns</h2>
<h3>By GT depth range</h3>
{_breakdown_table(res.data.get("by_depth_range") or [], "depth range")}
<h3>By image darkness (mean luminance)</h3>
{_breakdown_table(res.data.get("by_darkness") or [], "luminance")}
<h2>Protocol</h2>
{_protocol_table(res)}
<h2>Leaderboard: {_e(ds_info['name'])} / {_e(proto['name'])}</h2>
<p class="note">{board_note}</p>
{lb_html}
</body></html>
"""


def _summary_table(res: Results, results_sha: str, dataset, pred_path, pred_type: str) -> str:
    """The table at the top: dataset, split, image counts, predictions and results with their hashes, versions."""
    ds_info, counts = res.dataset, res.counts
    prov = res.data.get("provenance") or {}
    return _info_table([
        ("dataset", f"{_e(ds_info['name'])} ({_e(ds_info.get('kind', ''))}, {_e(ds_info.get('layout', ''))} layout)"),
        ("dataset root", f"<code>{_e(dataset.root)}</code>"),
        ("manifest sha256", f"<code>{_e(ds_info['manifest_hash'])}</code>"),
        ("split", _e(res.split)),
        ("images", f"{counts.get('images', '?')} ({counts.get('images_scored', counts.get('images', '?'))} scored, "
                   f"{counts.get('images_without_valid_gt', 0)} without a valid GT pixel), "
                   f"{counts.get('valid_pixels', '?')} valid GT pixels"),
        ("predictions", f"<code>{_e(pred_path)}</code> ({_e(pred_type)})"),
        ("predictions sha256", f"<code>{_e(res.predictions.get('sha256', ''))}</code>"),
        ("results", f"<code>{_e(res.path)}</code>"),
        ("results sha256", f"<code>{_e(results_sha)}</code>"),
        ("written by", f"{_e(prov.get('tool', 'nightbench eval'))} {_e(res.data.get('nightbench_version', ''))}; "
                       f"report by nightbench {_e(__version__)}"),
    ])


def _protocol_table(res: Results) -> str:
    """The protocol's rules as a table (crop, resize, valid GT range, scaling, clip, arithmetic, aggregation), with
    the definition's "not comparable with" and citation when it has them."""
    p, proto = res.protocol, res.protocol_definition
    crop = p.gt_crop
    box = "" if not crop else (f"box {crop['width']}x{crop['height']} at ({crop['x']}, {crop['y']})"
                               if crop["mode"] == "box" else f"centre {crop['width']}x{crop['height']}")
    rows = [
        ("name", f"<b>{_e(p.id)}</b>"),
        ("description", _e(p.description)),
        ("GT crop", "none" if not crop else box),
        ("resize", _e(f"{p.resize_method} on {p.resize_domain}")),
        ("valid GT", f"({_e(p.min_depth)}, {_e(p.max_depth)}{']' if p.max_inclusive else ')'} m"),
        ("scaling", _e(p.scaling if p.scaling == "none" else f"median ({p.median}, over {p.median_pixels} pixels)")),
        ("clip after scaling", _e("no" if p.clip is None else f"[{p.clip[0]:g}, {p.clip[1]:g}] m")),
        ("arithmetic", _e(p.arithmetic)),
        ("aggregation", _e(p.aggregation)),
    ]
    if proto.get("not_comparable_with"):
        rows.append(("not comparable with", _e(", ".join(proto["not_comparable_with"]))))
    if proto.get("citation"):
        rows.append(("citation", _e(proto["citation"])))
    return _info_table(rows)


def _excluded_warning(res: Results) -> str:
    """A warning naming (the first ten of) the images without a valid GT pixel, or "" when there are none."""
    excluded = (res.data.get("images_without_valid_gt") or {}).get("ids") or []
    if not excluded:
        return ""
    return (f'<p class="warn">{len(excluded)} image(s) without a valid GT pixel were excluded from every mean: '
            f"{_e(', '.join(excluded[:10]))}{' …' if len(excluded) > 10 else ''}</p>")


def _plots_html(res: Results, per_image) -> str:
    """The three plots as embedded PNGs: AbsRel by depth range, by darkness, and the per-image distribution."""
    abs_rel = np.array([r.metrics["abs_rel"] if r.metrics else np.nan for r in per_image.rows], dtype=np.float64)
    plots = [
        (plot_bins(res.data.get("by_depth_range") or [], "AbsRel by GT depth range", "GT depth"),
         "error by depth range"),
        (plot_bins(res.data.get("by_darkness") or [], "AbsRel by image darkness", "mean luminance (0-255)"),
         "error by darkness"),
        (plot_abs_rel_distribution(abs_rel), "distribution of per-image AbsRel"),
    ]
    return "".join(f'<img alt="{_e(alt)}" src="{_b64(png, "image/png")}">' for png, alt in plots)


def _board_note(board_path) -> str:
    """The note above the leaderboard: which board file it shows (or that it is missing) and the highlight rule."""
    return (f"Board file <code>{_e(board_path)}</code>" + ("" if Path(board_path).exists() else " (not found: "
            "only the published rows are shown)") + ". This result's row, once added with "
            "<code>nightbench leaderboard add</code>, is highlighted.")
