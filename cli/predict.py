"""``nightbench predict``: write <id>.npy depth predictions of a model for a dataset split."""

from __future__ import annotations

import click


def _size(ctx, param, value: str | None) -> tuple[int, int] | None:
    """``WxH`` -> (W, H), positive integers."""
    if value is None:
        return None
    w, sep, h = value.lower().partition("x")
    if not (sep and w.isdigit() and h.isdigit() and int(w) > 0 and int(h) > 0):
        raise click.BadParameter(f"expected WIDTHxHEIGHT in pixels (e.g. 1152x640), got '{value}'")
    return int(w), int(h)


resize_to_option = click.option(
    "--resize-to", callback=_size, default=None, metavar="WxH",
    help="Resize each prediction to W x H (nearest neighbour, the RNW protocols' rule) before writing, e.g. to the "
         "GT crop 1152x640 for a network trained on the crop squeezed to another aspect.")


flip_average_option = click.option(
    "--flip-average", is_flag=True,
    help="Also run the model on the mirrored image and blend the two disparities at the model's resolution with "
         "monodepth2's edge ramp (md4all's and monodepth2's '_pp' numbers).")


@click.command("predict")
@click.option("--model", required=True, help="Checkpoint (RUN_DIR/best.pt), rnw-checkpoint:PATH.ckpt (the RNW "
              "authors' released Lightning checkpoint), hf:ORG/NAME or hf:DIR (a Hugging Face depth model), "
              "monodepth2:DIR, or an entry point 'package.module:function'.")
@click.option("--pred-type", default=None, type=click.Choice(["depth", "disparity"]),
              help="What a Hugging Face model whose config does not say it outputs (DPT / MiDaS: disparity).")
@click.option("--dataset", required=True, type=click.Path(file_okay=False), help="Dataset directory.")
@click.option("--split", default="test", show_default=True)
@click.option("--out", "out", required=True, type=click.Path(file_okay=False), help="Prediction directory.")
@click.option("--device", default="cpu", show_default=True)
@click.option("--force", is_flag=True, help="Delete what nightbench wrote in --out (e.g. another model's "
              "predictions) and predict again; an interrupted run of the same model is continued without it.")
@resize_to_option
@flip_average_option
def predict(model, pred_type, dataset, split, out, device, force, resize_to, flip_average) -> None:
    """Predict depth (float32 metres, the model's resolution or --resize-to) for every frame of a split."""
    from nightbench.datasets.dataset import open_dataset
    from nightbench.predictors.files import MARKER
    from nightbench.predictors.predict import predict_into

    ds = open_dataset(dataset)
    run = predict_into(model, ds, split, out, device=device, force=force, resize_to=resize_to,
                       flip_average=flip_average, pred_type=pred_type)
    if run.kept:
        click.echo(f"{run.out}: already complete ({MARKER}): these predictions were finished with the same "
                   "model, dataset, split and options; nothing to do")
    else:
        click.echo(f"wrote {len(ds.split_ids(split))} predictions to {run.out}")
