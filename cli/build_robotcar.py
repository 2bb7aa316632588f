"""``nightbench build robotcar``: a thin click layer over :func:`nightbench.builders.robotcar.build_robotcar`."""

from __future__ import annotations

from pathlib import Path

import click
from nightbench.cli.build_options import build_execution_options, echo_summary, only_option

_GT_OPTIONS = [  # (option, GtParams field, click type, help); unset: the preset's value
    ("--pixel-rule", "pixel_rule", click.Choice(["central", "nearest"]),
     "Which point a GT pixel keeps: the one projecting closest to the pixel centre, or the nearest "
     "[default: central; rc-md4all: nearest]."),
    ("--bounds", "bounds", click.Choice(["image", "sdk"]),
     "Which projections are in the image: the rounded pixel lies in it, or the SDK's 0.5 <= u <= W-1, "
     "0.5 <= v <= H-1 [default: image; rc-md4all: sdk]."),
    ("--min-depth", "min_depth", click.FloatRange(min=0),
     "Drop points at most this far in front of the camera, metres [default: 0.1; rc-md4all: 0]."),
    ("--min-range", "min_range", click.FloatRange(min=0),
     "LMS returns with a range below this (m) are non-returns and dropped [default: 0.05; rc-md4all: 0, "
     "every return kept]."),
    ("--cloud-dtype", "cloud_dtype", click.Choice(["float64", "float32"]),
     "float32: round the accumulated cloud to float32 in the camera frame before projecting, as md4all stores "
     "it [default: float64; rc-md4all: float32]."),
]


def _gt_options(func):
    for flag, dest, kind, text in reversed(_GT_OPTIONS):
        func = click.option(flag, dest, type=kind, default=None, help=text)(func)
    return click.option("--occlusion/--no-occlusion", "occlusion", default=None,
                        help="Apply the visibility filter; --no-occlusion: GT as the SDK makes it "
                             "[default: on; rc-md4all: off].")(func)


@click.command("robotcar")
@click.option("--raw", "raw", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="ROOT holding the sequence folders as downloaded (stereo/, lms_front/, gps/, vo/, *.timestamps).")
@click.option("--calib", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="CALIB holding the SDK's extrinsics/ and models/ (your own copy; nightbench never ships them).")
@click.option("--preset", type=click.Choice(["rc-night", "rc-day", "rc-md4all"]), required=True,
              help="rc-night: sequence 2014-12-16-18-44-24; rc-day: 2014-12-09-13-21-02 (PBR references); "
                   "rc-md4all: md4all's test set, both sequences in one dataset (day-clear, night-clear) with "
                   "md4all's GT recipe as the defaults.")
@click.option("--out", type=click.Path(file_okay=False, path_type=Path),
              help="Output directory (required unless --counts).")
@click.option("--sequence", help="Sequence folder name, overriding the preset's (rc-night, rc-day).")
@click.option("--pose", type=click.Choice(["ins", "vo"]), default=None,
              help="Pose source: gps/ins.csv or vo/vo.csv [default: ins; rc-md4all: vo].")
@click.option("--pose-interp", type=click.Choice(["exact", "sdk-legacy"]), default=None,
              help="exact: linear + slerp between bracketing samples; sdk-legacy: reproduce the official SDK "
                   "(poses snap to the earlier sample, each scan takes the next scan's pose, last scan dropped) "
                   "[default: exact; rc-md4all: sdk-legacy].")
@click.option("--window", type=click.FloatRange(min=0, min_open=True), default=4.0, show_default=True,
              help="Accumulate front-LMS scans within +-SECONDS of each test image (the SDK's default is 10).")
@click.option("--test-split", type=click.Path(dir_okay=False, path_type=Path),
              help="Test timestamps (RNW's test_split.txt or one id per line) instead of nightbench's selection.")
@click.option("--train-split", type=click.Path(dir_okay=False, path_type=Path),
              help="Training frames (RNW's train_split.txt: runs separated by dash lines) instead of nightbench's.")
@click.option("--md4all-splits", type=click.Path(file_okay=False, path_type=Path),
              help="Folder with md4all's split files: the test frames of each sequence come from "
                   "DIR/<sequence>_test.txt, in file order (md4all distributes them to registered users).")
@click.option("--layout", type=click.Choice(["nightbench", "rnw"]), default="nightbench", show_default=True,
              help="nightbench's layout (dataset.json, frames.csv) or RNW's (OUT/<sequence>/rgb, depth, splits).")
@click.option("--min-speed", type=click.FloatRange(min=0), default=0.5, show_default=True,
              help="Frames slower than this (m/s) are static and dropped from training.")
@click.option("--test-fraction", type=click.FloatRange(min=0, max=1, min_open=True), default=0.2, show_default=True,
              help="Own test selection: the last share of the sequence (by time) that test frames come from.")
@click.option("--test-spacing", type=click.FloatRange(min=0), default=2.0, show_default=True,
              help="Own test selection: metres between chosen test frames.")
@click.option("--test-gap", type=click.FloatRange(min=0),
              help="Own test selection: seconds between the last training frame and the test region "
                   "[default: --window].")
@click.option("--min-gt-points", type=click.IntRange(min=0), default=500, show_default=True,
              help="Own test selection: reject frames with fewer GT pixels.")
@click.option("--counts", is_flag=True,
              help="Only print (JSON) what the build would make and read, then exit: the selection counts, the "
                   "frames, and for the images and the LMS scans it reads their number, download chunks, how many "
                   "are missing and how many absent files it does not need; no image or scan is opened.")
@_gt_options
@only_option
@build_execution_options
def build_robotcar(raw, calib, preset, out, sequence, pose, pose_interp, window, test_split, train_split,
                   md4all_splits, layout, counts, only, execution, resume, force, min_speed, test_fraction,
                   test_spacing, test_gap, min_gt_points, occlusion, **gt_values) -> None:
    """Build RC-Night / RC-Day / md4all's RobotCar test set from raw Oxford RobotCar logs with projected front-LMS
    ground truth."""
    import json
    from dataclasses import replace

    from nightbench.builders.robotcar import BuildOptions, preset_default
    from nightbench.builders.robotcar import build_robotcar as build
    from nightbench.builders.robotcar.build import planned_counts
    from nightbench.builders.robotcar.selection import SelectionParams
    from nightbench.errors import NightbenchError

    selection = replace(SelectionParams(), min_speed=min_speed, test_fraction=test_fraction, spacing=test_spacing,
                        min_gt_points=min_gt_points, gap_s=window if test_gap is None else test_gap)
    given = {k: v for k, v in {**gt_values, "occlusion": occlusion}.items() if v is not None}
    opts = BuildOptions(raw=raw, calib=calib, out=out, preset=preset, sequence=sequence, pose=pose, window=window,
                        pose_interp=pose_interp, test_split=test_split, train_split=train_split,
                        md4all_splits=md4all_splits, layout=layout, execution=execution, resume=resume, force=force,
                        selection=selection, gt=replace(preset_default(preset, "gt"), **given), only=only)
    if counts:
        click.echo(json.dumps(planned_counts(opts), indent=2))
        return
    if out is None:
        raise NightbenchError("--out is required (unless --counts)")
    echo_summary(build(opts))
