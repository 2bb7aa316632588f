"""The synthetic world: one known 3-D street rendered into raw Oxford RobotCar and nuScenes logs, day and night.

``write_robotcar_logs`` / ``write_nuscenes_logs`` write the files in the real datasets' formats;
``load_truth`` reads the metadata written beside them and answers analytic-truth queries (exact depth maps,
exact LiDAR points, exact poses). See docs/synthetic_world.md.
"""

from nightbench.synth.truth import SynthTruth, WorldRecord, load_truth


def write_robotcar_logs(*args, **kwargs):
    """See :func:`nightbench.synth.robotcar.write_robotcar_logs`."""
    from nightbench.synth.robotcar import write_robotcar_logs as impl

    return impl(*args, **kwargs)


def write_nuscenes_logs(*args, **kwargs):
    """See :func:`nightbench.synth.nuscenes.write_nuscenes_logs`."""
    from nightbench.synth.nuscenes import write_nuscenes_logs as impl

    return impl(*args, **kwargs)


__all__ = ["write_robotcar_logs", "write_nuscenes_logs", "load_truth", "SynthTruth", "WorldRecord"]
