"""``nightbench predict``: write <id>.npy depth predictions of a model for a dataset split."""

from __future__ import annotations

import click


@click.command("predict")
@click.option("--model", required=True, help="Checkpoint (RUN_DIR/best.pt) or entry point 'package.module:function'.")
@click.option("--dataset", required=True, type=click.Path(file_okay=False), help="Dataset directory.")
@click.option("--split", default="test", show_default=True)
@click.option("--out", "out", required=True, type=click.Path(file_okay=False), help="Prediction directory.")
@click.option("--device", default="cpu", show_default=True)
@click.option("--force", is_flag=True, help="Replace predictions of another model in --out.")
def predict(model, dataset, split, out, device, force) -> None:
    """Predict depth (float32 metres, the model's resolution) for every frame of a split."""
    from nightbench.datasets.reader import open_dataset
    from nightbench.predictors.run import predict_split

    ds = open_dataset(dataset)
    out_dir = predict_split(model, ds, split, out, device=device, force=force)
    click.echo(f"wrote {len(ds.split_ids(split))} predictions to {out_dir}")
