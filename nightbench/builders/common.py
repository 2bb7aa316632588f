"""Builder helpers shared by the dataset builders: a process-pool frame map with a progress bar, per-frame
resume records, GT depth statistics and the GT quality report (CSV + terminal summary)."""

from __future__ import annotations

import json
import multiprocessing
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import FIRST_EXCEPTION, ProcessPoolExecutor, wait
from pathlib import Path
from typing import Any

import numpy as np

from nightbench.errors import NightbenchError
from nightbench.io import atomic


class FrameError(Exception):
    """A per-frame failure carried back from a worker: ``(key, message, path)``, picklable."""

    def __init__(self, key: str, message: str, path: str | None):
        super().__init__(key, message, path)
        self.key, self.message, self.path = key, message, path

    def as_nightbench_error(self) -> NightbenchError:
        return NightbenchError(self.message, self.path)


def _guarded(func: Callable, key: str, item: Any) -> Any:
    try:
        return func(item)
    except NightbenchError as exc:
        raise FrameError(key, exc.message, exc.path) from None


def parallel_map(func: Callable[[Any], Any], items: Sequence[Any], keys: Sequence[str], *, workers: int = 1,
                 desc: str = "frames", skip_bad: bool = False, initializer: Callable | None = None,
                 initargs: tuple = (), chunksize: int = 4) -> tuple[dict[str, Any], dict[str, str]]:
    """Apply ``func`` to every item, in a process pool when ``workers > 1``, with a tqdm bar on stderr.

    Returns ``(results {key: value}, errors {key: 'path: message'})``. A :class:`NightbenchError` for one item
    stops the run (re-raised in the caller, pending work cancelled) unless ``skip_bad``, which records it and
    goes on. Workers are forked, so ``initializer(*initargs)`` can hand them large read-only state cheaply.
    """
    from tqdm import tqdm

    results: dict[str, Any] = {}
    errors: dict[str, str] = {}

    def record(exc: FrameError) -> None:
        if not skip_bad:
            raise exc.as_nightbench_error()
        errors[exc.key] = str(exc.as_nightbench_error())

    bar = tqdm(total=len(items), desc=desc, unit="frame", leave=False, dynamic_ncols=True, disable=None)
    try:
        if workers <= 1 or len(items) <= 1:
            if initializer is not None:
                initializer(*initargs)
            for key, item in zip(keys, items):
                try:
                    results[key] = _guarded(func, key, item)
                except FrameError as exc:
                    record(exc)
                bar.update(1)
            return results, errors
        ctx = multiprocessing.get_context("fork")
        with ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=initializer,
                                 initargs=initargs) as pool:
            pending = {pool.submit(_run_chunk, func, list(keys[i:i + chunksize]), list(items[i:i + chunksize]))
                       for i in range(0, len(items), chunksize)}
            try:
                while pending:
                    done, pending = wait(pending, return_when=FIRST_EXCEPTION)
                    for fut in done:
                        out, errs = fut.result()
                        results.update(out)
                        for e in errs:
                            record(e)
                        bar.update(len(out) + len(errs))
            except BaseException:
                for fut in pending:
                    fut.cancel()
                raise
        return results, errors
    finally:
        bar.close()


def _run_chunk(func: Callable, keys: list[str], items: list[Any]) -> tuple[dict[str, Any], list[FrameError]]:
    out, errs = {}, []
    for key, item in zip(keys, items):
        try:
            out[key] = _guarded(func, key, item)
        except FrameError as exc:
            errs.append(exc)
    return out, errs


def check_resume_parameters(path: Path, parameters: dict[str, Any], out: Path) -> None:
    """Record the parameters of a started build in ``path``; a resumed build must use the same ones, since the frames
    it already wrote would otherwise mix two builds. A record that cannot be read counts as different."""
    now = json.loads(json.dumps(parameters))
    if not path.is_file():
        atomic.write_json(path, parameters)
        return
    try:
        before = json.loads(path.read_text())
    except json.JSONDecodeError:
        before = None
    if before != now:
        changed = sorted(k for k in now if not isinstance(before, dict) or before.get(k) != now[k])
        raise NightbenchError(f"the interrupted build here used other parameters ({', '.join(changed)}); "
                              "resume it with the same options or use --force to start over", out)


# --- resume records ----------------------------------------------------------------------------------
class FrameRecords:
    """Per-frame JSON records under ``<root>/_partial/`` marking finished frames, for ``--resume``.

    A frame's outputs are written first and its record last (atomically), so a record means the frame is done.
    The folder is removed before the dataset is finalized (it is not part of the manifest).
    """

    def __init__(self, root: str | Path):
        self.dir = Path(root) / "_partial"

    def _path(self, key: str) -> Path:
        return self.dir / f"{key}.json"

    def load(self, key: str) -> dict | None:
        p = self._path(key)
        if not p.is_file():
            return None
        try:
            return json.loads(p.read_text())
        except json.JSONDecodeError:
            return None

    def save(self, key: str, record: dict) -> None:
        atomic.write_json(self._path(key), record)

    def clear(self) -> None:
        import shutil

        shutil.rmtree(self.dir, ignore_errors=True)


# --- GT statistics and report ------------------------------------------------------------------------
def depth_stats(depth: np.ndarray, crop: dict | None = None) -> dict[str, float | int]:
    """Statistics of a sparse GT map (H, W) float metres (0 = none): valid pixels, coverage of the image (and of
    ``crop`` {x, y, width, height} when given), depth min/median/max (0 when empty)."""
    valid = depth > 0
    n = int(valid.sum())
    v = depth[valid]
    out: dict[str, float | int] = {
        "valid_pixels": n,
        "coverage": n / depth.size,
        "depth_min": float(v.min()) if n else 0.0,
        "depth_median": float(np.median(v)) if n else 0.0,
        "depth_max": float(v.max()) if n else 0.0,
    }
    if crop is not None:
        c = valid[crop["y"]:crop["y"] + crop["height"], crop["x"]:crop["x"] + crop["width"]]
        out["valid_pixels_crop"] = int(c.sum())
        out["coverage_crop"] = float(c.mean())
    return out


def summarize_report(rows: Iterable[dict[str, Any]], columns: Sequence[str] = ("valid_pixels", "coverage",
                     "share_occluded", "depth_median", "depth_max")) -> str:
    """Terminal summary of a per-frame GT report: count, then min / median / max of each numeric column."""
    rows = list(rows)
    lines = [f"GT frames: {len(rows)}"]
    for c in columns:
        vals = np.array([float(r[c]) for r in rows if r.get(c) not in (None, "")], dtype=np.float64)
        if len(vals):
            lines.append(f"  {c:<16} min {vals.min():10.4g}   median {np.median(vals):10.4g}   "
                         f"max {vals.max():10.4g}")
    rejected = [r for r in rows if r.get("status") not in (None, "", "ok")]
    if rejected:
        lines.append(f"  rejected: {len(rejected)} (reasons in the GT report)")
    return "\n".join(lines)
