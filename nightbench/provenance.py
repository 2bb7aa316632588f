"""The provenance block embedded in every dataset and result file nightbench writes."""

from __future__ import annotations

import platform
import sys
from typing import Any

from nightbench import __version__


def provenance(tool: str, parameters: dict[str, Any] | None = None) -> dict[str, Any]:
    """Who wrote this and how: tool name, nightbench version, Python and numpy versions, parameters.

    No wall-clock time is recorded, so identical inputs give byte-identical outputs.
    """
    import numpy as np

    return {
        "tool": tool,
        "nightbench_version": __version__,
        "python": f"{sys.version_info.major}.{sys.version_info.minor}",
        "numpy": np.__version__,
        "platform": platform.system().lower(),
        "parameters": dict(parameters or {}),
    }
