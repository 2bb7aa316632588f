"""The ``nightbench eval`` job: open the dataset and protocol, (optionally predict), score, write results, format.

Every check that can fail on the user's input runs before anything is written; results.json is written last. OUT
follows the one output-folder policy (``nightbench.io.outdir``, docs/architecture.md) with eval's one flag,
``--force``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from nightbench.datasets.dataset import open_dataset
from nightbench.errors import NightbenchError
from nightbench.io.outdir import OutputDir
from nightbench.metrics.core import HIGHER_IS_BETTER, METRIC_NAMES, PAPER_METRICS
from nightbench.metrics.evaluate import Evaluation, check_protocol_fits, evaluate
from nightbench.metrics.results import PREDICTIONS_DIR, Results, build_results, results_dir, write_results
from nightbench.protocols import load_protocol


def default_out_dir(dataset_name: str, protocol_id: str, split: str) -> Path:
    """``results/<dataset>/<protocol>/<split>`` under the working directory."""
    return Path("results") / dataset_name / protocol_id.replace("@", "_v") / split


def run_eval(dataset_dir: str | Path, protocol: str, pred: str | Path | None = None, model: str | None = None,
             split: str = "test", out_dir: str | Path | None = None, workers: int = 1, pred_type: str | None = None,
             force: bool = False, device: str = "cpu", progress: bool = True,
             pred_scale: float | None = None, allow_modified: bool = False,
             resize_to: tuple[int, int] | None = None, pred_order: str | None = None,
             flip_average: bool = False, pack: str | Path | bool | None = None) -> Results:
    """Score ``pred`` (or the predictions of ``model``, written to OUT/pred, resized to ``resize_to`` = (width,
    height) when given, flip-averaged with ``flip_average``) under one protocol and write OUT/results.json +
    OUT/per_image.csv. ``pred_order`` pairs the rows of a stacked array with the ids (default: the protocol's);
    ``pack`` as :func:`nightbench.metrics.evaluate.evaluate`."""
    return run_eval_many(dataset_dir, [protocol], pred, model, split, out_dir, workers, pred_type, force, device,
                         progress, pred_scale, allow_modified, resize_to, pred_order, flip_average, pack)[0]


def run_eval_many(dataset_dir: str | Path, protocols: list[str], pred: str | Path | None = None,
                  model: str | None = None, split: str = "test", out_dir: str | Path | None = None,
                  workers: int = 1, pred_type: str | None = None, force: bool = False, device: str = "cpu",
                  progress: bool = True, pred_scale: float | None = None, allow_modified: bool = False,
                  resize_to: tuple[int, int] | None = None, pred_order: str | None = None,
                  flip_average: bool = False, pack: str | Path | bool | None = None) -> list[Results]:
    """:func:`run_eval` under several protocols in one pass over the data (each GT map and prediction read once):
    one results folder per protocol, OUT/<protocol> when ``out_dir`` is given (OUT itself for a single protocol),
    else the default folder of each. ``pred_type``: what the prediction files hold (default depth), or with
    ``model`` what a model source outputs when its config does not say (the files it writes hold depth)."""
    _check_options(pred, model, resize_to, flip_average, workers, protocols)
    protos = [load_protocol(p) for p in protocols]
    dataset = open_dataset(dataset_dir)
    for proto in protos:
        check_protocol_fits(dataset, proto)
    dataset.split_ids(split)  # unknown split -> error before anything else
    outs = [_out_dir(out_dir, dataset.name, proto.id, split, len(protos)) for proto in protos]
    pred_dir = (Path(out_dir) if out_dir is not None and len(protos) > 1 else outs[0]) / PREDICTIONS_DIR
    model_pred_type = pred_type
    pred, pred_type = (pred_dir, "depth") if model is not None else (pred, pred_type or "depth")
    parameters = _parameters(dataset_dir, split, pred, pred_type, model, pred_scale, allow_modified, resize_to,
                             pred_order, flip_average, pack)
    folders = [results_dir(out, {"protocol": proto.id, **parameters}, force) for out, proto in zip(outs, protos)]
    for folder in folders:
        folder.check()  # an OUT that is refused is refused before the work
    if model is not None:
        from nightbench.predictors.predict import predict_split

        predict_split(model, dataset, split, pred_dir, device=device, force=force, progress=progress,
                      resize_to=resize_to, flip_average=flip_average, pred_type=model_pred_type)
    evs = evaluate(dataset, split, pred, protos, pred_type=pred_type, workers=workers, progress=progress,
                   pred_scale=pred_scale, allow_modified=allow_modified, pred_order=pred_order, pack=pack)
    built = [build_results(ev, proto, dataset, split, pred, pred_type, {"protocol": proto.id, **parameters})
             for ev, proto in zip(evs, protos)]  # every check before the first write
    return [_write(folder, res, ev) for folder, res, ev in zip(folders, built, evs)]


def _check_options(pred: str | Path | None, model: str | None, resize_to: tuple[int, int] | None,
                   flip_average: bool, workers: int, protocols: list[str]) -> None:
    """The option combinations eval refuses, before anything is opened."""
    if (pred is None) == (model is None):
        raise NightbenchError("give exactly one of --pred (prediction files) or --model (a predictor to run)")
    if (resize_to is not None or flip_average) and model is None:
        raise NightbenchError("--resize-to and --flip-average apply to the predictions of --model; prediction files "
                              "are scored as they are")
    if workers < 1:
        raise NightbenchError(f"--workers must be >= 1, got {workers}")
    if not protocols or len(set(protocols)) != len(protocols):
        raise NightbenchError("name each --protocol once")


def _parameters(dataset_dir: str | Path, split: str, pred: str | Path, pred_type: str, model: str | None,
                pred_scale: float | None, allow_modified: bool, resize_to: tuple[int, int] | None,
                pred_order: str | None, flip_average: bool, pack: str | Path | bool | None) -> dict[str, Any]:
    """The parameters results.json records (options at their defaults are left out where earlier files had
    no key for them)."""
    parameters = {"dataset": str(Path(dataset_dir)), "split": split, "predictions": str(pred),
                  "pred_type": pred_type, "model": model, "pred_scale": pred_scale, "allow_modified": allow_modified,
                  "resize_to": None if resize_to is None else list(resize_to)}
    if pred_order is not None:
        parameters["pred_order"] = pred_order
    if flip_average:
        parameters["flip_average"] = True
    if pack is False:
        parameters["no_pack"] = True
    return parameters


def _write(folder: OutputDir, results: dict[str, Any], ev: Evaluation) -> Results:
    """Write one protocol's results under its folder's lock, record last (``--force`` deletes the earlier ones
    first)."""
    with folder:
        written = write_results(folder.root, results, ev)
        folder.complete()
    return written


def _out_dir(out_dir: str | Path | None, dataset_name: str, protocol_id: str, split: str, n: int) -> Path:
    if out_dir is None:
        return default_out_dir(dataset_name, protocol_id, split)
    return Path(out_dir) / protocol_id.replace("@", "_v") if n > 1 else Path(out_dir)


def _groups_table(groups: dict[str, dict[str, Any]]) -> list[str]:
    """The per-condition-group means as text lines (md4all's table: one row per group)."""
    lines = ["", "by condition group:", f"  {'group':<12}{'images':>7}" + "".join(f"{k:>10}" for k in PAPER_METRICS)]
    for name, g in groups.items():
        vals = "".join(f"{g[k]:>10.4f}" if g.get(k) is not None else f"{'-':>10}" for k in PAPER_METRICS)
        lines.append(f"  {name:<12}{g['images']:>7}{vals}")
    return lines


def format_results(res: Results) -> str:
    """A readable text table of a result: metrics with 95 % CIs, counts, groups, breakdowns, protocol notes."""
    results = res.data
    proto = results["protocol"]
    ds = results["dataset"]
    c = results["counts"]
    lines = [f"dataset  {ds['name']} ({ds['kind']}, {ds['layout']} layout)  split {results['split']}  "
             f"manifest {ds['manifest_hash'][:12]}",
             f"protocol {proto['name']}: {proto['description']}",
             f"images   {c['images']} ({c['images_scored']} scored, {c['images_without_valid_gt']} without a valid GT "
             f"pixel), {c['valid_pixels']} valid pixels", ""]
    lines.append(f"{'metric':<10}{'value':>10}   95% CI")
    for k in METRIC_NAMES:
        lo, hi = results["ci95"][k]
        arrow = "higher is better" if k in HIGHER_IS_BETTER else ""
        lines.append(f"{k:<10}{results['metrics'][k]:>10.4f}   [{lo:.4f}, {hi:.4f}]  {arrow}".rstrip())
    if res.groups:
        lines += _groups_table(res.groups)
    short = PAPER_METRICS[:5]
    for title, key in (("by GT depth range", "by_depth_range"), ("by darkness (mean luminance 0-255)",
                                                                  "by_darkness")):
        lines += ["", f"{title}:", f"  {'bin':<12}{'images':>7}" + "".join(f"{k:>10}" for k in short)]
        for b in results[key]:
            vals = "".join(f"{b['metrics'][k]:>10.4f}" if b["metrics"] else f"{'-':>10}" for k in short)
            lines.append(f"  {b['label']:<12}{b['images']:>7}{vals}")
    excluded = results.get("images_without_valid_gt", {}).get("ids", [])
    if excluded:
        shown = ", ".join(excluded[:5]) + (f" and {len(excluded) - 5} more" if len(excluded) > 5 else "")
        lines += ["", f"warning: {len(excluded)} image(s) without a valid GT pixel were excluded from the means: "
                      f"{shown}"]
    if proto.get("not_comparable_with"):
        lines += ["", f"note: results under {proto['name']} are not comparable with "
                      f"{', '.join(proto['not_comparable_with'])}."]
    if proto.get("notes"):
        lines.append(f"note: {proto['notes']}")
    return "\n".join(lines)
