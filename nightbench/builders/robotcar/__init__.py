"""The RobotCar builder: raw Oxford RobotCar logs -> RC-Night / RC-Day (docs/builder_robotcar.md).

``sequence`` loads one sequence and its calibration, ``frames`` selects frames and cuts training segments, ``gt``
accumulates LMS scans into GT depth, ``build`` runs the frames on the shared runner and finishes the layout,
``truthcheck`` compares a build with the synthetic world's analytic depth.
"""

from nightbench.builders.robotcar.build import LAYOUTS, PRESETS, TOOL, BuildOptions, build_robotcar

__all__ = ["LAYOUTS", "PRESETS", "TOOL", "BuildOptions", "build_robotcar"]
