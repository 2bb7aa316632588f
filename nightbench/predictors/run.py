"""Run a depth predictor over a dataset split and write ``<id>.npy`` files that ``nightbench eval`` reads.

A predictor spec is either a Python entry point ``package.module:function`` (a callable taking an RGB uint8
(H, W, 3) image and returning a depth (h, w) array in metres), or the path of a training checkpoint (``.pt``), loaded
through ``nightbench.train.checkpoint.predictor_from_checkpoint(path, device)``.
Writing is resumable: files already written are kept (atomic writes never leave partial ones), and
``.predict.json`` records the spec so that a directory is never silently filled by two different models.
"""

from __future__ import annotations

import importlib
import json
from collections.abc import Callable
from pathlib import Path

import numpy as np

from nightbench.datasets.reader import Dataset
from nightbench.errors import NightbenchError
from nightbench.io import atomic
from nightbench.io.hashing import sha256_file
from nightbench.predictors.files import as_2d_prediction
from nightbench.provenance import provenance

MARKER = ".predict.json"
Predictor = Callable[[np.ndarray], np.ndarray]


def load_predictor(spec: str, device: str = "cpu") -> Predictor:
    """Resolve ``spec`` (``module:function`` or a checkpoint path) to a callable rgb -> depth."""
    path = Path(spec)
    if path.is_file() or path.suffix in (".pt", ".pth", ".ckpt"):
        if not path.is_file():
            raise NightbenchError("checkpoint file does not exist", path)
        try:
            from nightbench.train.checkpoint import predictor_from_checkpoint
        except ImportError as exc:
            raise NightbenchError(f"cannot load checkpoints: nightbench.train.checkpoint is unavailable ({exc})",
                                  path) from None
        return predictor_from_checkpoint(path, device)
    if ":" not in spec:
        raise NightbenchError("a model is a checkpoint file path or a Python entry point 'package.module:function'",
                              spec)
    module_name, _, attr = spec.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise NightbenchError(f"cannot import module '{module_name}' ({exc})", spec) from None
    fn = module
    for part in attr.split("."):
        fn = getattr(fn, part, None)
        if fn is None:
            raise NightbenchError(f"module '{module_name}' has no attribute '{attr}'", spec)
    if not callable(fn):
        raise NightbenchError(f"'{attr}' in module '{module_name}' is not callable", spec)
    return fn


def _spec_identity(spec: str) -> dict:
    path = Path(spec)
    if path.is_file():
        return {"model": str(path.resolve()), "sha256": sha256_file(path)}
    return {"model": spec}


def resize_depth(depth: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """A depth map (h, w) resized to ``size`` = (width, height) by nearest neighbour: the rule of both RNW protocols,
    so a map resized to the protocol's GT crop scores exactly as the network's own output would."""
    import cv2

    return cv2.resize(np.ascontiguousarray(depth, dtype=np.float32), tuple(size), interpolation=cv2.INTER_NEAREST)


def predict_split(spec: str, dataset: Dataset, split: str, out_dir: str | Path, device: str = "cpu",
                  force: bool = False, progress: bool = True, resize_to: tuple[int, int] | None = None) -> Path:
    """Predict depth for every frame of ``split`` into ``out_dir/<id>.npy`` (float32 (h, w) metres), at the model's
    resolution or resized to ``resize_to`` = (width, height) (:func:`resize_depth`; e.g. to the GT crop for a network
    trained on the crop squeezed to another aspect, which the protocols' aspect check would refuse as it is).

    Resumes an interrupted run of the same model (existing files kept); refuses a directory filled by another
    model unless ``force`` (then its prediction files are replaced). Returns ``out_dir``.
    """
    from tqdm import tqdm

    out = Path(out_dir)
    ids = dataset.split_ids(split)
    resize_to = None if resize_to is None else [int(v) for v in resize_to]
    ident = {**_spec_identity(spec), "dataset": dataset.identity(), "split": split, "resize_to": resize_to}
    marker = out / MARKER
    if marker.is_file():
        try:
            previous = json.loads(marker.read_text())
        except json.JSONDecodeError:
            previous = None
        same = previous is not None and {k: previous.get(k) for k in ident} == ident
        if not same and not force:
            raise NightbenchError("prediction directory was written for another model, dataset or split; use "
                                  "--force to replace its predictions", out)
        if not same:
            for i in ids:
                (out / f"{i}.npy").unlink(missing_ok=True)
    elif out.is_dir() and any(out.glob("*.npy")) and not force:
        raise NightbenchError("prediction directory already holds .npy files of unknown origin; use --force to "
                              "replace them", out)
    predictor = load_predictor(spec, device)
    out.mkdir(parents=True, exist_ok=True)
    atomic.write_json(marker, {**ident, "provenance": provenance("nightbench predict", {"spec": spec, "split": split,
                                                                                         "resize_to": resize_to})})
    todo = [i for i in ids if not (out / f"{i}.npy").is_file() or force]
    for fid in tqdm(todo, desc="predict", unit="img", disable=not progress, file=None):
        rgb = dataset.load_image(fid)
        try:
            depth = predictor(rgb)
        except NightbenchError:
            raise
        except Exception as exc:
            raise NightbenchError(f"predictor failed on '{fid}' ({type(exc).__name__}: {exc})", spec) from exc
        depth = as_2d_prediction(depth, fid, spec)
        if resize_to is not None:
            depth = resize_depth(depth, resize_to)
        atomic.write_npy(out / f"{fid}.npy", depth.astype(np.float32))
    return out
