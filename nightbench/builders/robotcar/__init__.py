"""The RobotCar builder: raw Oxford RobotCar logs -> RC-Night / RC-Day / md4all's test set (docs/builder_robotcar.md).

``sequence`` loads one sequence and its calibration, ``selection`` selects frames and cuts training segments, ``gt``
accumulates LMS scans into GT depth, ``build`` runs the frames on the shared runner and finishes the layout,
``md4all`` holds md4all's sequences, crop and split-file format.
"""

from nightbench.builders.robotcar.build import (
    LAYOUTS,
    PRESETS,
    TOOL,
    BuildOptions,
    RobotCarBuilder,
    build_robotcar,
    preset_default,
    preset_sequences,
    resolve_options,
)

__all__ = ["LAYOUTS", "PRESETS", "TOOL", "BuildOptions", "RobotCarBuilder", "build_robotcar", "preset_default",
           "preset_sequences", "resolve_options"]
