"""Read JSON and YAML files with one-line errors: a missing file, bytes that are not UTF-8 and a syntax error
each become a :class:`NightbenchError` naming the file, never a traceback."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import yaml

from nightbench.errors import NightbenchError

# libyaml's safe loader when PyYAML was built with it (same documents, several times faster), else PyYAML's own.
SAFE_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


def read_text(path: str | Path, what: str = "file") -> str:
    """The file's text; ``what`` names it in errors (e.g. 'results file')."""
    path = Path(path)
    if not path.is_file():
        raise NightbenchError(f"{what} does not exist", path)
    try:
        return path.read_bytes().decode("utf-8")
    except UnicodeDecodeError as exc:
        raise NightbenchError(f"{what} is not UTF-8 text (byte {exc.start})", path) from None
    except OSError as exc:
        raise NightbenchError(f"{what} cannot be read ({exc.strerror})", path) from None


def read_json(path: str | Path, what: str = "file") -> Any:
    """Parsed JSON of the file."""
    try:
        return json.loads(read_text(path, what))
    except json.JSONDecodeError as exc:
        raise NightbenchError(f"{what} is not valid JSON ({exc.msg} at line {exc.lineno})", path) from None


def read_yaml(path: str | Path, what: str = "file") -> Any:
    """Parsed YAML (safe loader) of the file."""
    try:
        return yaml.load(read_text(path, what), Loader=SAFE_LOADER)
    except yaml.YAMLError as exc:
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        raise NightbenchError(f"{what} is not valid YAML ({problem}{where})", path) from None
