"""``nightbench eval``: score depth predictions on a dataset split under a named protocol."""

from __future__ import annotations

import click
from nightbench.cli.predict import flip_average_option, resize_to_option


@click.command("eval")
@click.option("--dataset", "dataset_dir", required=True, type=click.Path(file_okay=False, path_type=str),
              help="Dataset directory (nightbench layout or RNW's RobotCar/nuScenes layout).")
@click.option("--pred", default=None, type=click.Path(path_type=str),
              help="Prediction directory (<id>.npy/.npz/16-bit .png) or stacked predictions.npy in split order.")
@click.option("--model", default=None,
              help="Instead of --pred: a model to run (writes OUT/pred): a checkpoint RUN/best.pt, "
                   "rnw-checkpoint:PATH.ckpt (RNW's released models), hf:ORG/NAME or hf:DIR (Hugging Face depth "
                   "models), monodepth2:DIR, or a 'package.module:function'.")
@click.option("--protocol", "protocols", required=True, multiple=True,
              help="Protocol name (rnw-robotcar, rnw-robotcar@1) or a .yaml file; repeat it to score several "
                   "protocols in one pass (one results folder each: OUT/<protocol>).")
@click.option("--split", default="test", show_default=True, help="Split to score (e.g. test, night_test).")
@click.option("--out", "out_dir", default=None, type=click.Path(path_type=str),
              help="Output directory [default: results/<dataset>/<protocol>/<split>].")
@click.option("--workers", default=1, show_default=True, type=int, help="Processes scoring images in parallel.")
@click.option("--pred-type", default=None, type=click.Choice(["depth", "disparity"]),
              help="What the prediction files hold [default: depth]; with --model hf:..., what a model whose config "
                   "does not say it outputs.")
@click.option("--pred-scale", type=float, default=None, metavar="S",
              help="Divide .npy/.npz predictions by S to get metres (required for integer arrays, e.g. 256 for "
                   "KITTI-style 16-bit values; 16-bit PNGs always hold depth x 256).")
@click.option("--allow-modified", is_flag=True,
              help="Score GT / split files that differ from the build manifest; results.json lists them and names "
                   "the data actually read.")
@click.option("--pred-order", type=click.Choice(["split", "sorted"]), default=None,
              help="Row order of a stacked predictions.npy: the split file's order, or the ids sorted (STEPS). "
                   "Default: the protocol's; an ids file beside the array (predictions.ids.txt) wins over both.")
@click.option("--pack", default=None, type=click.Path(path_type=str),
              help="The split's GT pack (a gt_pack_<split>.npz, or the folder `nightbench pack --out` wrote it to); "
                   "default: the pack beside the data, when there is one.")
@click.option("--no-pack", is_flag=True, help="Read the per-frame GT files even when a pack is there.")
@click.option("--device", default="cpu", show_default=True, help="Device for --model checkpoints.")
@resize_to_option
@flip_average_option
@click.option("--force", is_flag=True, help="Delete the results nightbench wrote in OUT (and, with --model, its "
              "predictions) and write them again; files nightbench did not write are never deleted.")
@click.option("--quiet", is_flag=True, help="No progress bar.")
def eval_cmd(dataset_dir, pred, model, protocols, split, out_dir, workers, pred_type, pred_scale, allow_modified,
             pred_order, pack, no_pack, device, resize_to, flip_average, force, quiet):
    """Score predictions: writes OUT/results.json and OUT/per_image.csv and prints the table."""
    from nightbench.errors import NightbenchError
    from nightbench.metrics.eval_run import format_results, run_eval_many
    from nightbench.metrics.results import PER_IMAGE_NAME

    if pack is not None and no_pack:
        raise NightbenchError("give --pack or --no-pack, not both")
    every = run_eval_many(dataset_dir, list(protocols), pred=pred, model=model, split=split, out_dir=out_dir,
                          workers=workers, pred_type=pred_type, force=force, device=device, progress=not quiet,
                          pred_scale=pred_scale, allow_modified=allow_modified, resize_to=resize_to,
                          pred_order=pred_order, flip_average=flip_average, pack=False if no_pack else pack)
    for k, results in enumerate(every):
        click.echo(("\n" if k else "") + format_results(results))
        click.echo(f"\nwrote {results.path} and {PER_IMAGE_NAME}")
    if every[0].data["gt_source"]["kind"] == "files" and not no_pack:
        click.echo(f"note: no GT pack for this split, so every GT map was read and hashed; `nightbench pack "
                   f"{dataset_dir}` (or --out PACK_DIR, then eval --pack PACK_DIR) writes one once for faster evals",
                   err=True)
