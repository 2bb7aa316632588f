"""The nuScenes builder: raw nuScenes through the official devkit -> NS-Night / NS-Day (docs/builder_nuscenes.md).

``plan`` decides the scenes and frames from the devkit's tables alone, ``gt`` projects LIDAR_TOP sweeps into GT
depth, ``build`` runs the frames on the shared runner and finishes the layout.
"""

from nightbench.builders.nuscenes.build import LAYOUTS, TOOL, build_nuscenes, frame_gt

__all__ = ["LAYOUTS", "TOOL", "build_nuscenes", "frame_gt"]
