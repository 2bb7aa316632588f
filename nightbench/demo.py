"""``nightbench demo``: the whole pipeline end to end on the synthetic world, reusing what is already built.

Stages (each skipped when its output is already complete, so a re-run only does what is missing):
synthetic raw logs (RobotCar day + night, nuScenes day + night) -> RC-Night, RC-Day, NS-Night, NS-Day datasets
-> a day model and an RNW model per benchmark -> predictions -> ``nightbench eval`` under the matching protocol,
beside two references (a constant depth and the untrained networks) -> a leaderboard beside the paper's published
rows -> one HTML report per result.
``demo_summary.json`` in the output directory names every artefact.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from nightbench import facts
from nightbench.datasets.layouts import NIGHTBENCH
from nightbench.io.atomic import write_json, write_text
from nightbench.metrics.results import Results, read_results, results_path
from nightbench.provenance import provenance


@dataclass(frozen=True)
class DemoScale:
    """Sizes of one demo run: raw log lengths, training length and resolution."""

    robotcar_frames: int
    nuscenes_seconds: float
    day_steps: int  # iterations of each day model
    rnw_steps: dict[str, int]  # iterations of each RNW model, per benchmark ("rc", "ns")
    train_size: tuple[int, int]  # (width, height) of both benchmarks' networks, divisible by 32
    encoder_layers: int
    batch_size: int
    lr: float  # constant (no warm-up, no decay): the recipes' 1e-4 needs far more iterations than a demo has
    render_scale: float  # the synthetic cameras render at this fraction of their size (the files keep theirs)
    learns: bool  # trained long enough to beat the references (what the demo prints before training)


# 128x64 squeezes RC-Night's 1152x640 crop (aspect 1.8) to aspect 2, as the CI learning test does: the smallest
# size at the protocol's aspect that the networks take (288x160) costs 4x the time per iteration. The RobotCar
# predictions are resized to the protocol's GT crop (nightbench eval --resize-to), which scores them as the
# protocol's nearest-neighbour rule would score the network's own output.
# Iterations, measured on this world (AbsRel on the night test split; the table in docs/getting_started.md): RNW
# on NS-Night is below a constant depth from about 120 iterations on and clearly so at 160; on RC-Night 60 suffice.
FULL = DemoScale(robotcar_frames=128, nuscenes_seconds=3.0, day_steps=60, rnw_steps={"rc": 60, "ns": 160},
                 train_size=(128, 64), encoder_layers=18, batch_size=4, lr=3e-4, render_scale=0.5, learns=True)
QUICK = DemoScale(robotcar_frames=32, nuscenes_seconds=0.5, day_steps=2, rnw_steps={"rc": 2, "ns": 2},
                  train_size=(128, 64), encoder_layers=18, batch_size=1, lr=3e-4, render_scale=0.5, learns=False)

# (model key, leaderboard method) of every row the demo scores on each night benchmark: the two trained models,
# then the two references a trained model has to beat to show that it learned anything.
REFERENCE_ROWS = (("rnw", "RNW"), ("day", "day model on night"), ("constant", "constant depth (reference)"),
                  ("untrained", "untrained network (reference)"))
RC_SEQUENCES = {"rc-day": (facts.ROBOTCAR_DAY_SEQUENCE, False), "rc-night": (facts.ROBOTCAR_NIGHT_SEQUENCE, True)}
DEMO_NUSCENES_SCENES = {"day_scenes": 2, "night_scenes": 2, "rain_scenes": 0}  # scene-0001.. day, then night
NIGHT_BENCHMARKS = (("robotcar", "rc-night"), ("nuscenes", "ns-night"))  # (dataset kind, night dataset)


def run_demo(out: str | Path = "nightbench-demo", quick: bool = False, seed: int = 0, progress: bool = True,
             echo: Callable[[str], None] = print) -> dict[str, Any]:
    """Run (or complete) the demo in ``out``; returns the summary written to ``out/demo_summary.json``."""
    from nightbench.leaderboard.board import DEFAULT_BOARD

    out = Path(out).resolve()
    scale = QUICK if quick else FULL
    summary: dict[str, Any] = {"provenance": provenance("nightbench demo", {"quick": quick, "seed": seed,
                                                                             **scale.__dict__}),
                               "raw": {}, "datasets": {}, "models": {}, "results": {}, "reports": {}}
    run = _DemoRun(out, out / DEFAULT_BOARD, scale, seed, progress, echo, summary)

    clock = _StageClock(echo)
    clock.start("[1/5] synthetic raw logs")
    rc_raw, ns_raw = _stage_raw(run)
    clock.start("[2/5] datasets")
    _stage_datasets(run, rc_raw, ns_raw)
    clock.start("[3/5] training (day model, then RNW) on CPU")
    echo(_training_note(scale))
    _stage_training(run)
    clock.start("[4/5] predict + evaluate + leaderboard")
    _stage_scores(run)
    clock.start("[5/5] reports")
    _stage_reports(run)
    clock.start(None)
    summary["stage_seconds"] = clock.seconds
    write_json(out / "demo_summary.json", summary)
    echo(_where(summary, out))
    return summary


@dataclass(frozen=True)
class _DemoRun:
    """What every stage of one demo run shares: where it writes, its sizes and options, and the summary that the
    stages fill in (``summary``, a dict, is written to ``demo_summary.json`` at the end)."""

    out: Path
    board: Path
    scale: DemoScale
    seed: int
    progress: bool
    echo: Callable[[str], None]
    summary: dict[str, Any]


def _stage_raw(run: _DemoRun) -> tuple[Path, Path]:
    """Stage 1: the synthetic RobotCar and nuScenes raw logs, named in ``summary["raw"]``; returns both roots."""
    rc_raw = _synth_robotcar(run.out / "raw" / "robotcar", run.scale, run.seed, run.progress)
    ns_raw = _synth_nuscenes(run.out / "raw" / "nuscenes", run.scale, run.seed, run.progress)
    run.summary["raw"] = {"robotcar": str(rc_raw), "nuscenes": str(ns_raw)}
    return rc_raw, ns_raw


def _stage_datasets(run: _DemoRun, rc_raw: Path, ns_raw: Path) -> None:
    """Stage 2: RC-Day, RC-Night, NS-Day and NS-Night built from the raw logs, named in ``summary["datasets"]``."""
    datasets = run.summary["datasets"]
    for name in ("rc-day", "rc-night"):
        datasets[name] = str(_build_robotcar(rc_raw, run.out / "datasets" / name, name, run.progress))
    for name in ("ns-day", "ns-night"):
        datasets[name] = str(_build_nuscenes(ns_raw, run.out / "datasets" / name, name, run.progress))


def _stage_training(run: _DemoRun) -> None:
    """Stage 3: per benchmark a day model, an RNW model on top of it and an untrained network, named in
    ``summary["models"]``."""
    from nightbench.models.checkpoint import BEST_NAME

    scale, progress, models = run.scale, run.progress, run.summary["models"]
    for bench in (facts.DEFAULT_RECIPE[kind] for kind, _ in NIGHT_BENCHMARKS):
        day_ds, night_ds = run.summary["datasets"][f"{bench}-day"], run.summary["datasets"][f"{bench}-night"]
        overrides = _overrides(scale, run.seed)
        day_run = _train("day", bench, day_ds, run.out / "runs" / f"{bench}-day",
                         overrides + [f"max_steps={scale.day_steps}"], progress=progress)
        rnw_run = _train("rnw", bench, night_ds, run.out / "runs" / f"{bench}-rnw",
                         overrides + [f"max_steps={scale.rnw_steps[bench]}"], day_dataset=day_ds,
                         day_model=day_run / BEST_NAME, progress=progress)
        untrained = _train("day", bench, day_ds, run.out / "runs" / f"{bench}-untrained",
                           overrides + ["max_steps=0"], progress=progress)
        models[f"{bench}-day"] = str(day_run / BEST_NAME)
        models[f"{bench}-rnw"] = str(rnw_run / BEST_NAME)
        models[f"{bench}-untrained"] = str(untrained / BEST_NAME)


def _stage_scores(run: _DemoRun) -> None:
    """Stage 4: every row of ``REFERENCE_ROWS`` predicted and evaluated on both night benchmarks and put on the
    board (``summary["results"]``), then one comparison line per benchmark (``summary["comparison"]``)."""
    comparison = []
    for kind, dataset in NIGHT_BENCHMARKS:
        bench = facts.DEFAULT_RECIPE[kind]
        abs_rel = _score_benchmark(run, dataset, facts.DEFAULT_PROTOCOL[kind], bench)
        comparison.append(_comparison_line(dataset, abs_rel, _significance(run.summary["results"], dataset, bench,
                                                                           abs_rel)))
    run.summary["comparison"] = comparison
    run.echo("\n".join(comparison))


def _score_benchmark(run: _DemoRun, dataset: str, protocol: str, bench: str) -> dict[str, float]:
    """The rows of ``REFERENCE_ROWS`` on one night benchmark: evaluated (or read back), added to the board when
    missing there, printed; returns model key -> AbsRel."""
    from nightbench.leaderboard.board import add_result
    from nightbench.metrics.eval_run import format_results

    resize_to = _protocol_crop(protocol)
    dataset_dir = run.summary["datasets"][dataset]
    constant = _constant_predictions(dataset_dir, run.out / "predictions" / dataset / "constant",
                                     resize_to or run.scale.train_size)
    abs_rel = {}
    for key, method in REFERENCE_ROWS:
        model = run.summary["models"].get(f"{bench}-{key}")
        res_dir = run.out / "results" / dataset / f"{bench}-{key}"
        results = _evaluate(dataset_dir, protocol, res_dir, run.progress,
                            model=model, pred=None if model else constant, resize_to=resize_to)
        if not _on_board(run.board, results.path):
            add_result(results.path, f"{method} (nightbench demo)", run.board, replace=True)
        run.summary["results"][f"{dataset}/{bench}-{key}"] = str(results.path)
        abs_rel[key] = results.metrics["abs_rel"]
        run.echo(format_results(results))
    return abs_rel


def _stage_reports(run: _DemoRun) -> None:
    """Stage 5: one HTML report per result (``summary["reports"]``) and one Markdown leaderboard per night
    benchmark (``summary["leaderboard"]``), each printed."""
    from nightbench.leaderboard.board import all_rows, select
    from nightbench.leaderboard.render import render_md

    summary = run.summary
    for key, res_path in summary["results"].items():
        summary["reports"][key] = str(_report(Path(res_path).parent, run.board, run.progress))
    summary["leaderboard"] = {"csv": str(run.board)}
    for kind, dataset in NIGHT_BENCHMARKS:
        protocol = facts.DEFAULT_PROTOCOL[kind]
        md = run.out / f"leaderboard_{dataset}.md"
        write_text(md, render_md(select(all_rows(run.board, published="all"), dataset=dataset,
                                        protocol=protocol), single=True))
        summary["leaderboard"][dataset] = str(md)
        run.echo(md.read_text())


class _StageClock:
    """Announces each stage and records how long it took (printed and kept in the summary)."""

    def __init__(self, echo: Callable[[str], None]):
        self.echo, self.seconds, self._name, self._t0 = echo, {}, None, 0.0

    def start(self, name: str | None) -> None:
        now = time.perf_counter()
        if self._name is not None:
            self.seconds[self._name] = round(now - self._t0, 1)
            self.echo(f"    done in {now - self._t0:.1f} s")
        if name is not None:
            self.echo(name)
        self._name, self._t0 = name, now


def _training_note(scale: DemoScale) -> str:
    rnw = set(scale.rnw_steps.values())
    rnw_text = str(rnw.pop()) if len(rnw) == 1 else ", ".join(f"{n} on {b.upper()}" for b, n in
                                                               scale.rnw_steps.items())
    steps = (f"{scale.day_steps} iterations per day model and {rnw_text} per RNW model at batch "
             f"{scale.batch_size}, {scale.train_size[0]}x{scale.train_size[1]}, from scratch")
    if scale.learns:
        return (f"note: {steps}: far from the paper's training, but on this synthetic world enough for RNW to beat a "
                "constant depth and the untrained network clearly (the comparison lines after the scores say whether "
                "it did)")
    return (f"note: {steps} is a check that every stage connects, not enough to learn depth: the scores below are "
            "those of untrained-looking networks (run the demo without --quick to see learning)")


def _overrides(scale: DemoScale, seed: int) -> list[str]:
    return [f"width={scale.train_size[0]}", f"height={scale.train_size[1]}", f"batch_size={scale.batch_size}",
            f"encoder_layers={scale.encoder_layers}", f"seed={seed}", f"lr={scale.lr}", "warmup_iters=0",
            "lr_decay_epochs=[]", "epochs=1000", "num_workers=0", "preview_every=50", "checkpoint_every=0",
            "epoch_checkpoint_every=0", "pretrained=none", "pose_pretrained=none"]


def _protocol_crop(protocol: str) -> tuple[int, int] | None:
    """(width, height) of the protocol's GT crop, to which the demo resizes RobotCar predictions; None when the
    protocol has no crop (nuScenes: the demo's 128x64 already has the 1536x768 GT's aspect)."""
    from nightbench.protocols import load_protocol

    crop = load_protocol(protocol).gt_crop
    return None if crop is None else (int(crop["width"]), int(crop["height"]))


def _synth_robotcar(root: Path, scale: DemoScale, seed: int, progress: bool) -> Path:
    from nightbench.synth import write_robotcar_logs

    for sequence, night in RC_SEQUENCES.values():
        write_robotcar_logs(root, night=night, frames=scale.robotcar_frames, seed=seed, sequence=sequence,
                            render_scale=scale.render_scale, resume=True, progress=progress)
    return root


def _synth_nuscenes(root: Path, scale: DemoScale, seed: int, progress: bool) -> Path:
    from nightbench.synth import write_nuscenes_logs

    return write_nuscenes_logs(root, version="v1.0-mini", **DEMO_NUSCENES_SCENES,
                               seconds_per_scene=scale.nuscenes_seconds, seed=seed, render_scale=scale.render_scale,
                               resume=True, progress=progress)


def _build_robotcar(raw: Path, out: Path, preset: str, progress: bool) -> Path:
    from nightbench.builders.robotcar import BuildOptions, build_robotcar
    from nightbench.builders.runner import Execution

    if not (out / NIGHTBENCH.marker).is_file():
        build_robotcar(BuildOptions(raw=raw, calib=raw, out=out, preset=preset, resume=out.exists(),
                                    execution=Execution(progress=progress)))
    return out


def _build_nuscenes(dataroot: Path, out: Path, preset: str, progress: bool) -> Path:
    """The first scene of the condition trains, the other is the test scene (synthetic scene names are not the
    devkit's official mini split). The synthetic world numbers its scenes day first, then night."""
    from nightbench.builders.nuscenes import build_nuscenes
    from nightbench.builders.runner import Execution

    if (out / NIGHTBENCH.marker).is_file():
        return out
    first = 1 if preset == "ns-day" else 1 + DEMO_NUSCENES_SCENES["day_scenes"]
    train_file = out.parent / f"{preset}_train_scenes.txt"
    write_text(train_file, f"scene-{first:04d}\n")
    build_nuscenes(dataroot, "v1.0-mini", preset, out, train_scenes=train_file, resume=out.exists(),
                   execution=Execution(progress=progress))
    return out


def _train(mode: str, recipe: str, dataset: str, run_dir: Path, overrides: list[str], progress: bool,
           day_dataset: str | None = None, day_model: Path | None = None) -> Path:
    from nightbench.models.checkpoint import BEST_NAME, LAST_NAME
    from nightbench.train.loop import train
    from nightbench.train.recipes import resolve

    if (run_dir / BEST_NAME).is_file():
        return run_dir
    resume = (run_dir / LAST_NAME).is_file()
    resolved = None if resume else resolve(recipe, overrides, mode=mode)
    return Path(train(mode, dataset, run_dir, resolved, day_dataset=day_dataset, day_model=day_model,
                      resume=resume, device="cpu", progress=progress))


def _evaluate(dataset: str, protocol: str, res_dir: Path, progress: bool, model: str | None = None,
              pred: Path | None = None, resize_to: tuple[int, int] | None = None) -> Results:
    from nightbench.metrics.eval_run import run_eval

    if results_path(res_dir).is_file():
        return read_results(res_dir)
    return run_eval(dataset, protocol, pred=pred, model=model, out_dir=res_dir, force=res_dir.exists(),
                    progress=progress, resize_to=resize_to if model else None)


def _on_board(board: Path, results: Path) -> bool:
    """Whether ``results`` (this very file, by content) already has its row on ``board``."""
    from nightbench.io.hashing import sha256_file
    from nightbench.leaderboard.board import load_board

    return board.is_file() and sha256_file(results) in set(load_board(board)["results_sha256"])


def _report(res_dir: Path, board: Path, progress: bool) -> Path:
    """RES_DIR/report.html, rendered again only when it is older than its results or the board (which embeds the
    board's rows), so a re-run that changed nothing renders none."""
    from nightbench.report.html import REPORT_NAME, build_report

    html = res_dir / REPORT_NAME
    inputs = (results_path(res_dir), board)
    if html.is_file() and html.stat().st_mtime_ns >= max(p.stat().st_mtime_ns for p in inputs):
        return html
    return build_report(res_dir, board=board, progress=progress)


def _constant_predictions(dataset: str, out: Path, size: tuple[int, int]) -> Path:
    """One ``<id>.npy`` per test frame, a (height, width) map of 1 m: under median scaling the constant-depth
    reference, i.e. every pixel predicted at the image's median GT depth."""
    import numpy as np

    from nightbench.datasets.dataset import open_dataset
    from nightbench.io.atomic import write_npy

    ones = np.ones((size[1], size[0]), np.float32)
    for frame_id in open_dataset(dataset).split_ids("test"):
        if not (out / f"{frame_id}.npy").is_file():
            write_npy(out / f"{frame_id}.npy", ones)
    return out


CLEAR_MARGIN = 0.9  # "clearly better": at most 90 % of the better reference's AbsRel (and a significant difference)
TRAINED, REFERENCES = ("rnw", "day"), ("constant", "untrained")


def comparison_verdict(abs_rel: dict[str, float], significant: dict[str, bool]) -> str:
    """Whether the better trained model (RNW or the day model) beats both references clearly on AbsRel: at most
    ``CLEAR_MARGIN`` times the better reference's, and significantly better than each (``significant``: reference
    -> the paired bootstrap's 95 % interval of the improvement lies above 0)."""
    best = min(TRAINED, key=lambda k: abs_rel[k])
    reference = min(abs_rel[k] for k in REFERENCES)
    name = "RNW" if best == "rnw" else "the day model"
    if abs_rel[best] <= CLEAR_MARGIN * reference and all(significant[k] for k in REFERENCES):
        return (f"learned: {name} beats both references clearly (AbsRel at most {CLEAR_MARGIN:g}x theirs, "
                "significantly lower in a paired bootstrap)")
    if abs_rel[best] < reference:
        return (f"no clear learning: {name} is below both references by {100 * (1 - abs_rel[best] / reference):.1f} %"
                f" (learning needs at least {100 * (1 - CLEAR_MARGIN):g} % and a significant difference)")
    return "no learning shown: neither trained model beats both references"


def _significance(results: dict[str, str], dataset: str, bench: str, abs_rel: dict[str, float]) -> dict[str, bool]:
    """Reference -> whether the better trained model's AbsRel is significantly lower (``nightbench compare``'s
    paired bootstrap over the test images)."""
    from nightbench.metrics.compare import compare_results

    best = min(TRAINED, key=lambda k: abs_rel[k])
    trained = results[f"{dataset}/{bench}-{best}"]
    if read_results(trained).counts["images"] < 2:  # one image proves nothing (--quick)
        return dict.fromkeys(REFERENCES, False)
    return {ref: compare_results(results[f"{dataset}/{bench}-{ref}"], trained)["metrics"]["abs_rel"]
            ["b_significantly_better"] for ref in REFERENCES}


def _comparison_line(dataset: str, abs_rel: dict[str, float], significant: dict[str, bool]) -> str:
    return (f"{dataset} AbsRel: RNW {abs_rel['rnw']:.4f}, day model {abs_rel['day']:.4f} | references: constant "
            f"depth {abs_rel['constant']:.4f}, untrained network {abs_rel['untrained']:.4f} -> "
            f"{comparison_verdict(abs_rel, significant)}")


def _where(summary: dict[str, Any], out: Path) -> str:
    lines = [f"demo finished: everything is under {out}", f"  summary:     {out / 'demo_summary.json'}"]
    for section in ("datasets", "models", "results", "reports"):
        for key, path in summary[section].items():
            lines.append(f"  {section[:-1]:<10} {key:<22} {path}")
    lines.append(f"  leaderboard {summary['leaderboard']['csv']}")
    return "\n".join(lines)
