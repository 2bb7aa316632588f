"""``nightbench build nuscenes``: a thin click layer over :func:`nightbench.builders.nuscenes.build_nuscenes`."""

from __future__ import annotations

import json

import click
from nightbench.cli.build_options import build_execution_options, echo_summary, only_option


@click.command("nuscenes")
@click.option("--dataroot", required=True, type=click.Path(file_okay=False), help="nuScenes root (tables, samples/, "
              "sweeps/, maps/).")
@click.option("--version", "version", default="v1.0-trainval", show_default=True,
              help="Table version folder, e.g. v1.0-trainval or v1.0-mini.")
@click.option("--preset", type=click.Choice(["ns-night", "ns-day", "ns-md4all"]), default="ns-night",
              show_default=True,
              help="ns-night: scenes whose description mentions night; ns-day: neither night nor rain; ns-md4all: "
                   "md4all's test set (every CAM_FRONT key frame of the devkit's val scenes, full size, md4all's GT "
                   "and condition labels; nightbench layout, no training part).")
@click.option("--out", type=click.Path(file_okay=False), help="Output directory (required unless --counts).")
@click.option("--train-scenes", type=click.Path(dir_okay=False),
              help="File of training scene tokens or names (e.g. RNW's night_train_split.txt); default: the "
                   "devkit's official train split. The other selected scenes form the test pool.")
@click.option("--test-split", type=click.Path(dir_okay=False),
              help="File of CAM_FRONT basenames (no extension, samples/ or sweeps/) to use as test frames instead "
                   "of the key frames of the test pool (e.g. RNW's night_test_split.txt).")
@click.option("--lidar-sweeps", type=click.IntRange(min=1), default=1, show_default=True,
              help="LIDAR_TOP sweeps accumulated around each test frame (>1: denser GT with an occlusion filter).")
@click.option("--min-dist", type=click.FloatRange(min=0), default=1.0, show_default=True,
              help="Keep LiDAR points more than this many metres in front of the camera.")
@click.option("--occlusion/--no-occlusion", default=None,
              help="Drop GT points hidden from the camera (occlusion test). Default: on for --lidar-sweeps > 1, off "
                   "for one sweep (the paper's GT); --occlusion also cleans single-sweep GT.")
@click.option("--layout", type=click.Choice(["nightbench", "rnw"]), default="nightbench", show_default=True,
              help="nightbench's layout (dataset.json, frames.csv) or what RNW's code reads.")
@click.option("--scale", type=click.FloatRange(min=0, min_open=True, max=1),
              help="Resize training images after the 1536x768 crop. Default: 0.5 with --layout rnw (768x384, what "
                   "RNW's released nuScenes configs train on without resizing), 1 with --layout nightbench.")
@click.option("--min-gt-points", type=click.IntRange(min=0),
              help="Reject test frames with fewer GT pixels (frames a --test-split names are kept and flagged in "
                   "gt_stats.csv). Default: 500; ns-md4all keeps every frame.")
@click.option("--counts", is_flag=True, help="Only print the scenes/frames per condition and the planned build "
              "(from the tables alone: no image or LiDAR file is opened), then exit. ns-md4all: the frames per "
              "condition label and the descriptions that matched 'rain' only inside another word.")
@only_option
@build_execution_options
def build_nuscenes(dataroot, version, preset, out, train_scenes, test_split, lidar_sweeps, min_dist, occlusion, layout,
                   scale, min_gt_points, counts, only, execution, resume, force) -> None:
    """Build NS-Night / NS-Day (or md4all's val) from raw nuScenes with projected LIDAR_TOP ground truth."""
    from nightbench.builders.nuscenes import build_nuscenes as build
    from nightbench.builders.nuscenes.build import check_md4all_options
    from nightbench.builders.nuscenes.plan import planned_counts
    from nightbench.errors import NightbenchError

    if preset == "ns-md4all":  # before anything is read, also for --counts
        check_md4all_options(layout, min_dist, occlusion, scale, min_gt_points)
    if counts:
        click.echo(json.dumps(planned_counts(dataroot, version, preset, train_scenes, test_split, lidar_sweeps,
                                             only), indent=2))
        return
    if out is None:
        raise NightbenchError("--out is required (unless --counts)")
    echo_summary(build(dataroot, version, preset, out, train_scenes=train_scenes, test_split=test_split,
                       lidar_sweeps=lidar_sweeps, min_dist=min_dist, occlusion=occlusion, layout=layout, scale=scale,
                       min_gt_points=min_gt_points, execution=execution, resume=resume, force=force, only=only))
