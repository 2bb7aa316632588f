"""The nuScenes builder: raw nuScenes through the official devkit -> NS-Night / NS-Day, or md4all's val benchmark
(``ns-md4all``) (docs/builder_nuscenes.md).

``plan`` decides the scenes and frames from the devkit's tables alone, ``gt`` projects LIDAR_TOP sweeps into GT
depth (``gt_md4all``: md4all's GT in the devkit's own arithmetic), ``build`` runs the frames on the shared runner
and finishes the layout.
"""

from nightbench.builders.nuscenes.build import LAYOUTS, TOOL, NuScenesBuilder, build_nuscenes, frame_gt

__all__ = ["LAYOUTS", "TOOL", "NuScenesBuilder", "build_nuscenes", "frame_gt"]
