"""``nightbench train day|rnw``: train the bundled RNW baseline (thin layer over nightbench.train.loop)."""

from __future__ import annotations

from pathlib import Path

import click

from nightbench.train.recipes import ABLATIONS

_common = [
    click.option("--out", "out", type=click.Path(file_okay=False), default=None,
                 help="Run directory (checkpoints, scalars.csv, previews/)."),
    click.option("--recipe", default="rc", show_default=True, help="Bundled recipe (rc, ns) or a YAML file."),
    click.option("--set", "overrides", multiple=True, metavar="KEY=VALUE",
                 help="Override a recipe key, e.g. --set width=192 --set epochs=1 (repeatable)."),
    click.option("--resume", "resume_dir", type=click.Path(file_okay=False), default=None,
                 help="Continue the run in this directory from its last.pt, exactly (a finished run: nothing to do, "
                      "unless --set changes a run-control key such as max_steps)."),
    click.option("--force", is_flag=True,
                 help="Delete what an earlier run wrote in --out (e.g. one killed before its first last.pt) and start "
                      "over; a folder holding files nightbench did not write is refused."),
    click.option("--pretrained", default=None, metavar="imagenet|none|FILE",
                 help="Depth encoder initialisation: imagenet (the recipes' default; torchvision's weights through the "
                      "torch hub cache, downloaded once), none (from scratch, with a warning) or a local torchvision "
                      "state_dict. imagenet/none also set the pose encoder unless --pose-pretrained is given."),
    click.option("--pose-pretrained", default=None, metavar="imagenet|none|FILE",
                 help="Pose encoder (ResNet-18) initialisation, likewise."),
    click.option("--device", default="auto", show_default=True, help="cpu, cuda, cuda:N or auto."),
    click.option("--no-progress", is_flag=True, help="Hide the progress bar."),
]


def _with_common(fn):
    for opt in reversed(_common):
        fn = opt(fn)
    return fn


def _run(mode: str, dataset, out, recipe, overrides, resume_dir, force, pretrained, pose_pretrained, device,
         no_progress, *, ablation=None, day_dataset=None, day_model=None) -> None:
    from nightbench.errors import NightbenchError
    from nightbench.train.loop import train as train_fn
    from nightbench.train.recipes import resolve

    if resume_dir is None and out is None:
        raise NightbenchError("give --out RUN_DIR (or --resume RUN_DIR)")
    if resume_dir is not None and out is not None and out != resume_dir:
        raise NightbenchError("--resume continues its own directory; drop --out or make it the same", out)
    overrides = list(overrides)
    resolved = None
    if resume_dir is None:
        if dataset is None:
            raise NightbenchError("--dataset is required")
        if pretrained:
            overrides.append(f"pretrained={pretrained}")
            if pose_pretrained is None and pretrained.lower() in ("imagenet", "none"):
                pose_pretrained = pretrained
        if pose_pretrained:
            overrides.append(f"pose_pretrained={pose_pretrained}")
        resolved = resolve(recipe, overrides, mode=mode, ablation=ablation)
        overrides = []
    run_dir = train_fn(mode, dataset, resume_dir or out, resolved, day_dataset=day_dataset, day_model=day_model,
                       resume=resume_dir is not None, overrides=overrides,
                       device=None if device == "auto" else device, progress=not no_progress, force=force)
    import os

    from nightbench.models.checkpoint import BEST_NAME

    if os.environ.get("RANK", "0") == "0":  # under torchrun only the first process reports
        click.echo(f"trained {mode} model: {Path(run_dir) / BEST_NAME}")


@click.group("train")
def train() -> None:
    """Train the day model (self-supervised, daytime) and then RNW on night data."""


@train.command("day")
@click.option("--dataset", type=click.Path(file_okay=False), default=None, help="Daytime dataset directory.")
@_with_common
def day(dataset, out, recipe, overrides, resume_dir, force, pretrained, pose_pretrained, device, no_progress) -> None:
    """Train the day model (the released mono2_*_day recipe: photometric + smoothness with MCIE; no SBM or PBR)."""
    _run("day", dataset, out, recipe, overrides, resume_dir, force, pretrained, pose_pretrained, device, no_progress)


@train.command("rnw")
@click.option("--dataset", type=click.Path(file_okay=False), default=None, help="Night dataset directory.")
@click.option("--day-dataset", type=click.Path(file_okay=False), default=None,
              help="Daytime dataset whose frames give PBR's reference depths.")
@click.option("--day-model", type=click.Path(dir_okay=False), default=None,
              help="Day model checkpoint: RUN/best.pt, or an epoch checkpoint such as RUN/epoch_005.pt (the epoch the "
                   "released RobotCar config uses; epoch_011.pt for nuScenes).")
@click.option("--ablation", type=click.Choice(list(ABLATIONS)), default=None,
              help="One of the paper's ablation rows (default: the recipe's switches, i.e. full).")
@_with_common
def rnw(dataset, day_dataset, day_model, ablation, out, recipe, overrides, resume_dir, force, pretrained,
        pose_pretrained, device, no_progress) -> None:
    """Train RNW (PBR + MCIE + SBM, each switchable) on night data."""
    _run("rnw", dataset, out, recipe, overrides, resume_dir, force, pretrained, pose_pretrained, device, no_progress,
         ablation=ablation, day_dataset=day_dataset, day_model=day_model)
