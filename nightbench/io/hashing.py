"""SHA-256 content hashes and manifests: the identity of every dataset and result nightbench writes."""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterable
from pathlib import Path

_CHUNK = 1 << 20


def sha256_file(path: str | Path) -> str:
    """Hex SHA-256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(_CHUNK):
            h.update(chunk)
    return h.hexdigest()


def sha256_bytes(data: bytes) -> str:
    """Hex SHA-256 of bytes."""
    return hashlib.sha256(data).hexdigest()


def build_manifest(root: str | Path, files: Iterable[str | Path]) -> dict[str, str]:
    """Map each file (relative to ``root``, POSIX separators) to its SHA-256, sorted by path."""
    root = Path(root).resolve()
    rel = sorted({_relative(Path(f), root) for f in files})
    return {r: sha256_file(root / r) for r in rel}


def _relative(path: Path, root: Path) -> str:
    """``path`` relative to ``root``: paths under ``root`` (absolute or not) are made relative, others kept."""
    resolved = path.resolve()
    if resolved.is_relative_to(root):
        return resolved.relative_to(root).as_posix()
    return path.as_posix()


def manifest_hash(manifest: dict[str, str]) -> str:
    """One SHA-256 over a manifest (canonical JSON), naming the whole content of a dataset."""
    return sha256_bytes(json.dumps(manifest, sort_keys=True, separators=(",", ":")).encode())
