"""``nightbench demo``: the end-to-end job on the built-in synthetic world."""

from __future__ import annotations

from pathlib import Path

import click


@click.command("demo")
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), default=Path("nightbench-demo"),
              show_default=True, help="Directory for everything the demo writes (re-runs reuse it).")
@click.option("--quick", is_flag=True, help="Smaller logs and a few training steps (under 2 minutes).")
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True, help="Synthetic world seed.")
@click.option("--no-progress", is_flag=True, help="Hide progress bars.")
def demo(out: Path, quick: bool, seed: int, no_progress: bool) -> None:
    """Synthesise raw logs, build RC/NS day+night datasets, train, predict, evaluate, rank and report."""
    from nightbench.demo import run_demo

    run_demo(out, quick=quick, seed=seed, progress=not no_progress, echo=click.echo)
