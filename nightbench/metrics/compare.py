"""``nightbench compare A B``: is method B significantly better than method A on the same images?

Both results must come from the same protocol definition, the same dataset content (manifest hash) and the same
split; otherwise the comparison is refused with the reason. The test is a paired bootstrap over the per-image
metrics of the images both scored (see :func:`nightbench.metrics.bootstrap.paired_bootstrap`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from nightbench.errors import NightbenchError
from nightbench.metrics.bootstrap import DEFAULT_SEED, PAIRED_RESAMPLES, paired_bootstrap
from nightbench.metrics.core import HIGHER_IS_BETTER, METRIC_NAMES
from nightbench.metrics.results import PerImageRow, Results, read_results
from nightbench.provenance import provenance


def check_comparable(a: Results, b: Results) -> None:
    """Refuse results under different protocols, datasets or splits, naming the difference. Protocols are compared
    by their scoring rules (fields a result of an older nightbench lacks take their defaults)."""
    pa, pb = a.protocol.scoring_rules(), b.protocol.scoring_rules()
    if pa != pb:
        if pa.get("name") != pb.get("name"):
            why = f"protocol {pa.get('name')} vs {pb.get('name')}"
        else:
            keys = sorted(k for k in set(pa) | set(pb) if pa.get(k) != pb.get(k))
            why = f"protocol {pa.get('name')} definitions differ in {', '.join(keys)}"
        raise NightbenchError(f"cannot compare results under different protocols ({why})", b.path)
    da, db = a.dataset, b.dataset
    if da.get("manifest_hash") != db.get("manifest_hash"):
        raise NightbenchError(f"cannot compare results on different datasets ({da.get('name')} "
                              f"{str(da.get('manifest_hash'))[:12]} vs {db.get('name')} "
                              f"{str(db.get('manifest_hash'))[:12]}: manifest hashes differ)", b.path)
    if a.split != b.split:
        raise NightbenchError(f"cannot compare results on different splits ({a.split} vs {b.split})", b.path)


def _matrix(rows: dict[str, PerImageRow], ids: list[str]) -> np.ndarray:
    return np.array([[rows[i].metrics[k] for k in METRIC_NAMES] for i in ids], dtype=np.float64)


def compare_results(path_a: str | Path, path_b: str | Path, n_boot: int = PAIRED_RESAMPLES,
                    seed: int = DEFAULT_SEED) -> dict[str, Any]:
    """Paired bootstrap of B against A over their common scored images; the comparison as a dict."""
    a, b = read_results(path_a), read_results(path_b)
    check_comparable(a, b)
    rows_a, rows_b = a.per_image().by_id, b.per_image().by_id
    scored_a = {i for i, r in rows_a.items() if r.metrics is not None}
    scored_b = {i for i, r in rows_b.items() if r.metrics is not None}
    if set(rows_a) != set(rows_b) or scored_a != scored_b:
        only_a, only_b = sorted(scored_a - scored_b), sorted(scored_b - scored_a)
        raise NightbenchError(f"per-image results cover different images ({len(only_a)} scored only in A, "
                              f"{len(only_b)} only in B, e.g. {(only_a or only_b or ['?'])[0]})", b.path)
    ids = [i for i in rows_a if i in scored_a]  # A's order (split order)
    if len(ids) < 2:
        raise NightbenchError("a paired bootstrap needs at least 2 scored images in common", b.path)
    ma, mb = _matrix(rows_a, ids), _matrix(rows_b, ids)
    hib = np.array([k in HIGHER_IS_BETTER for k in METRIC_NAMES])
    st = paired_bootstrap(ma, mb, hib, n_boot=n_boot, seed=seed)
    per_metric = {}
    for j, k in enumerate(METRIC_NAMES):
        per_metric[k] = {
            "a": float(ma[:, j].mean()), "b": float(mb[:, j].mean()),
            "higher_is_better": bool(hib[j]),
            "improvement": float(st["improvement"][j]),
            "ci95": [float(st["ci_lo"][j]), float(st["ci_hi"][j])],
            "p_value": float(st["p_value"][j]),
            "b_significantly_better": bool(st["b_better"][j]),
            "b_significantly_worse": bool(st["ci_hi"][j] < 0),
        }
    return {
        "format": "nightbench-compare", "format_version": 1,
        "provenance": provenance("nightbench compare", {"a": str(a.path), "b": str(b.path),
                                                        "resamples": n_boot, "seed": seed}),
        "a": {"path": str(a.path), "predictions_sha256": a.predictions.get("sha256")},
        "b": {"path": str(b.path), "predictions_sha256": b.predictions.get("sha256")},
        "protocol": a.protocol_id, "dataset": a.dataset, "split": a.split,
        "images": len(ids), "method": {"kind": "paired percentile bootstrap over images", "resamples": n_boot,
                                       "seed": seed, "level": 0.95,
                                       "improvement": "mean(A - B) for errors, mean(B - A) for a1-a3; > 0 = B better",
                                       "significant": "the whole 95% interval of the improvement lies above 0"},
        "metrics": per_metric,
    }


def format_comparison(c: dict[str, Any]) -> str:
    """Readable table of a comparison: per metric A, B, improvement, its 95 % CI, p-value and the verdict."""
    lines = [f"A: {c['a']['path']}", f"B: {c['b']['path']}",
             f"protocol {c['protocol']}  dataset {c['dataset']['name']}  split {c['split']}  "
             f"{c['images']} paired images, {c['method']['resamples']} bootstrap resamples", "",
             f"{'metric':<10}{'A':>10}{'B':>10}{'improvement':>13}   {'95% CI':<22}{'p':>7}  verdict"]
    for k, m in c["metrics"].items():
        verdict = ("B significantly better" if m["b_significantly_better"] else
                   "B significantly worse" if m["b_significantly_worse"] else "no significant difference")
        ci = f"[{m['ci95'][0]:+.4f}, {m['ci95'][1]:+.4f}]"
        lines.append(f"{k:<10}{m['a']:>10.4f}{m['b']:>10.4f}{m['improvement']:>+13.4f}   {ci:<22}"
                     f"{m['p_value']:>7.4f}  {verdict}")
    return "\n".join(lines)
