"""Dataset integrity: the files of a dataset against the manifest its build recorded (or a shared manifest file).

Three users: ``nightbench verify`` (every file), ``nightbench manifest`` (a shareable file of paths, sizes and
SHA-256 without any data, so two groups can prove that their privately built datasets are byte-identical), and
``nightbench eval``, which compares the GT maps it scored (hashed from the bytes it read) and the split / frame
tables with the build manifest. Marker files (``dataset.json``, the RNW build records) and hidden files are not
part of a manifest: a marker records the output path, which differs between two identical builds.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from nightbench import __version__
from nightbench.datasets.dataset import Dataset, open_dataset
from nightbench.datasets.layouts import data_files
from nightbench.errors import NightbenchError
from nightbench.io import atomic
from nightbench.io.hashing import manifest_hash, sha256_file
from nightbench.io.structured import read_json

MANIFEST_FORMAT = "nightbench-manifest"


@dataclass
class ManifestDiff:
    """How the files on disk differ from a manifest (POSIX paths relative to the dataset root, sorted)."""

    checked: int
    changed: list[str] = field(default_factory=list)
    missing: list[str] = field(default_factory=list)
    extra: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not (self.changed or self.missing or self.extra)

    @property
    def count(self) -> int:
        return len(self.changed) + len(self.missing) + len(self.extra)

    def first(self) -> str:
        """The first difference, e.g. ``gt/0001.npy (changed)``."""
        for kind, items in (("changed", self.changed), ("missing", self.missing), ("not in the manifest", self.extra)):
            if items:
                return f"{items[0]} ({kind})"
        return ""

    def summary(self) -> str:
        return (f"{len(self.changed)} changed, {len(self.missing)} missing, {len(self.extra)} not in the manifest "
                f"of {self.checked} file(s) checked")

    def as_dict(self) -> dict[str, Any]:
        return {"files_checked": self.checked, "changed": self.changed, "missing": self.missing, "extra": self.extra}


def recorded_manifest(dataset: Dataset) -> dict[str, str] | None:
    """The {relative path: SHA-256} manifest the dataset's build recorded, or None (not built by nightbench)."""
    manifest = dataset.meta.get("manifest")
    return manifest if isinstance(manifest, dict) else None


def diff_manifests(expected: dict[str, str], actual: dict[str, str], present: set[str], scope: set[str]
                   ) -> ManifestDiff:
    """``actual``: hashes of the files read; ``present``: files that exist within ``scope`` (the manifest paths
    and folders checked). Changed = read with another hash; missing = expected in scope but absent; extra =
    present in scope but not expected."""
    changed = sorted(p for p, h in actual.items() if p in expected and expected[p] != h)
    in_scope = {p for p in expected if p in scope or _folder(p) in scope}
    missing = sorted(p for p in in_scope if p not in present)
    extra = sorted(p for p in present if p not in expected)
    return ManifestDiff(len(actual), changed, missing, extra)


def _folder(rel: str) -> str:
    return rel.rsplit("/", 1)[0] if "/" in rel else ""


def load_manifest_file(path: str | Path) -> dict[str, Any]:
    """A file written by :func:`write_manifest` -> its dict; one-line errors for anything else."""
    obj = read_json(Path(path), "manifest file")
    if not isinstance(obj, dict) or obj.get("format") != MANIFEST_FORMAT or not isinstance(obj.get("files"), dict):
        raise NightbenchError(f"not a nightbench manifest (no 'format': '{MANIFEST_FORMAT}' with 'files')", path)
    return obj


def _hash_rel(rel: str, root: str) -> str:
    return sha256_file(Path(root) / rel)


def hash_files(root: Path, rels: list[str], workers: int = 1, progress: bool = True,
               desc: str = "verify") -> dict[str, str]:
    """SHA-256 of each relative path (``workers`` processes, progress bar) -> {rel: sha}."""
    from tqdm import tqdm

    fn = functools.partial(_hash_rel, root=str(root))
    bar = functools.partial(tqdm, total=len(rels), desc=desc, unit="file", disable=not progress)
    if workers <= 1:
        hashes = list(bar(map(fn, rels)))
    else:
        from concurrent.futures import ProcessPoolExecutor  # here: eval, which imports this module, never needs it

        with ProcessPoolExecutor(max_workers=workers) as pool:
            hashes = list(bar(pool.map(fn, rels, chunksize=max(1, min(64, len(rels) // (4 * workers) or 1)))))
    return dict(zip(rels, hashes))


def verify_dataset(path: str | Path, manifest: str | Path | None = None, workers: int = 1,
                   progress: bool = True) -> tuple[Dataset, ManifestDiff]:
    """Every file of the dataset against its build manifest, or against a shared manifest file."""
    if workers < 1:
        raise NightbenchError(f"--workers must be >= 1, got {workers}")
    dataset = open_dataset(path)
    if manifest is not None:
        shared = load_manifest_file(manifest)["files"]
        expected = {k: v["sha256"] if isinstance(v, dict) else v for k, v in shared.items()}
    else:
        expected = recorded_manifest(dataset)
        if expected is None:
            raise NightbenchError("no build manifest here (not built by nightbench); give --manifest FILE",
                                  dataset.root)
    present = data_files(dataset.root)
    actual = hash_files(dataset.root, [p for p in present if p in expected], workers, progress)
    diff = diff_manifests(expected, actual, set(present), set(expected))
    return dataset, diff


def write_manifest(path: str | Path, out: str | Path, workers: int = 1, progress: bool = True) -> dict[str, Any]:
    """Write a shareable manifest of a dataset: paths, sizes, SHA-256, the dataset identity, nightbench version and
    the build parameters; no data. The dataset must match its own build manifest first, when it has one."""
    dataset = open_dataset(path)
    rels = data_files(dataset.root)
    hashes = hash_files(dataset.root, rels, workers, progress, desc="manifest")
    recorded = recorded_manifest(dataset)
    if recorded is not None:
        diff = diff_manifests(recorded, hashes, set(rels), set(recorded))
        if not diff.ok:
            raise NightbenchError(f"dataset differs from its build manifest ({diff.summary()}; first: "
                                  f"{diff.first()}); run nightbench verify", dataset.root)
    files = {r: {"size": (dataset.root / r).stat().st_size, "sha256": hashes[r]} for r in rels}
    provenance = dataset.meta.get("provenance") or {}
    obj = {"format": MANIFEST_FORMAT, "format_version": 1, "nightbench_version": __version__,
           "dataset": {"name": dataset.name, "kind": dataset.kind, "layout": dataset.layout,
                       "manifest_hash": manifest_hash(hashes)},
           "build": {"tool": provenance.get("tool"), "nightbench_version": provenance.get("nightbench_version"),
                     "parameters": _shareable(provenance.get("parameters") or {})},
           "files": files}
    atomic.write_json(out, obj)
    return obj


def _shareable(parameters: dict[str, Any]) -> dict[str, Any]:
    """Build parameters without local paths (raw data, output), which differ between two groups' machines."""
    return {k: v for k, v in parameters.items() if not (isinstance(v, str) and ("/" in v or "\\" in v))}
