"""The one exception type that the CLI turns into a one-line message and a non-zero exit."""

from __future__ import annotations

from pathlib import Path


class NightbenchError(Exception):
    """A problem with the user's input (a file, a parameter): reported in one line, never as a traceback.

    ``path`` names the file concerned, when there is one; it is prefixed to the message.
    """

    def __init__(self, message: str, path: str | Path | None = None):
        self.path = None if path is None else str(path)
        self.message = " ".join(str(message).split())
        super().__init__(self.message if self.path is None else f"{self.path}: {self.message}")
