"""``nightbench build robotcar|nuscenes``: the two builders, each in its own module."""

from __future__ import annotations

import click
from nightbench.cli.build_nuscenes import build_nuscenes
from nightbench.cli.build_robotcar import build_robotcar


@click.group()
def build() -> None:
    """Build benchmark datasets from raw logs."""


build.add_command(build_robotcar, "robotcar")
build.add_command(build_nuscenes, "nuscenes")
