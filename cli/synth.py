"""``nightbench synth robotcar|nuscenes``: render the synthetic world into raw dataset logs (thin click layer)."""

from __future__ import annotations

import click


@click.group()
def synth() -> None:
    """Render the synthetic world into raw RobotCar / nuScenes logs (day, night, rain) with analytic truth."""


RENDER_SCALE = click.option("--render-scale", default=1.0, show_default=True,
                             type=click.FloatRange(0, 1, min_open=True),
                             help="Render the camera at this fraction of its size and resize (faster; the files keep "
                                  "their size, the truth is unchanged).")


@synth.command("robotcar")
@click.option("--out", "out", required=True, type=click.Path(file_okay=False), help="RobotCar ROOT to write into.")
@click.option("--night", is_flag=True, help="Night sequence 2014-12-16-18-44-24 (day: 2014-12-09-13-21-02).")
@click.option("--frames", default=64, show_default=True, type=click.IntRange(2), help="Stereo frames (~16 Hz).")
@click.option("--seed", default=0, show_default=True, type=click.IntRange(0), help="World seed.")
@click.option("--sequence", default=None, help="Sequence folder name (YYYY-MM-DD-HH-MM-SS).")
@click.option("--moving-car", is_flag=True, help="Add an oncoming car (truth follows it per timestamp).")
@RENDER_SCALE
@click.option("--resume", is_flag=True, help="Continue an interrupted run with the same parameters, keeping written "
              "frames (a finished one: nothing to do).")
@click.option("--force", is_flag=True, help="Delete the synthetic sequence nightbench wrote there and write it again.")
def synth_robotcar(out, night, frames, seed, sequence, moving_car, render_scale, resume, force) -> None:
    """Write ROOT/<sequence>/ (stereo/left, lms_front, gps/ins.csv, vo/vo.csv) plus extrinsics/ and models/."""
    from nightbench.synth.robotcar import write_robotcar_logs

    root = write_robotcar_logs(out, night=night, frames=frames, seed=seed, sequence=sequence,
                               moving_car=moving_car, render_scale=render_scale, resume=resume, force=force)
    click.echo(str(root))


@synth.command("nuscenes")
@click.option("--out", "out", required=True, type=click.Path(file_okay=False), help="nuScenes DATAROOT to write.")
@click.option("--night", is_flag=True, help="Write only night scenes (default: day, night and one rain scene).")
@click.option("--frames", default=9, show_default=True, type=click.IntRange(2),
              help="Key frames (samples, 2 Hz) per scene: a scene lasts (frames - 1) / 2 seconds.")
@click.option("--seed", default=0, show_default=True, type=click.IntRange(0), help="World seed.")
@click.option("--version", "version", default="v1.0-mini", show_default=True, help="Table folder name.")
@click.option("--day-scenes", default=2, show_default=True, type=click.IntRange(0))
@click.option("--night-scenes", default=2, show_default=True, type=click.IntRange(0))
@click.option("--rain-scenes", default=1, show_default=True, type=click.IntRange(0))
@click.option("--scene", "scenes", multiple=True, type=(str, click.Choice(["day", "night", "rain"]), str),
              metavar="NAME CONDITION DESCRIPTION",
              help="Write this scene (repeatable, in scene-table order) instead of the numbered day/night/rain "
                   "scenes, e.g. --scene scene-0916 night 'Night, parking lot' (the devkit's mini_val names).")
@click.option("--moving-car", is_flag=True, help="Add an oncoming car in every scene.")
@RENDER_SCALE
@click.option("--resume", is_flag=True, help="Continue an interrupted run with the same parameters, keeping written "
              "files (a finished one: nothing to do).")
@click.option("--force", is_flag=True, help="Delete the synthetic dataroot nightbench wrote there and write it again.")
def synth_nuscenes(out, night, frames, seed, version, day_scenes, night_scenes, rain_scenes, scenes, moving_car,
                   render_scale, resume, force) -> None:
    """Write DATAROOT/<version>/ (13 tables), samples/, sweeps/ and maps/ for CAM_FRONT and LIDAR_TOP."""
    from nightbench.errors import NightbenchError
    from nightbench.synth.nuscenes import write_nuscenes_logs

    if scenes and night:
        raise NightbenchError("give --night or --scene, not both")
    if night:
        day_scenes, rain_scenes = 0, 0
    root = write_nuscenes_logs(out, version=version, day_scenes=day_scenes, night_scenes=night_scenes,
                               rain_scenes=rain_scenes, seconds_per_scene=(frames - 1) / 2.0, seed=seed,
                               scenes=list(scenes) or None, moving_car=moving_car, render_scale=render_scale,
                               resume=resume, force=force)
    click.echo(str(root))
