"""Run a depth predictor over a dataset split and write ``<id>.npy`` files that ``nightbench eval`` reads.

A predictor spec is either a Python entry point ``package.module:function`` (a callable taking an RGB uint8
(H, W, 3) image and returning a depth (h, w) array in metres), or the path of a training checkpoint (``.pt``), loaded
through ``nightbench.models.inference.predictor_from_checkpoint(path, device)``, or ``rnw-checkpoint:PATH.ckpt``
(``rnw-checkpoint:robotcar:PATH`` / ``rnw-checkpoint:nuscenes:PATH`` to fix the test script): one of the RNW
authors' released Lightning checkpoints, predicted with RNW's test-time path
(``nightbench.models.rnw_release``).
The prediction folder follows the one output-folder policy (``nightbench.io.outdir``, docs/architecture.md):
writing is resumable (files already written are kept; atomic writes never leave partial ones), and
``.predict.json``, written last, records the model, dataset, split and options, so that a folder is never silently
filled by two different models.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from nightbench.datasets.dataset import Dataset
from nightbench.errors import NightbenchError
from nightbench.geometry.crops import Crop
from nightbench.io import atomic
from nightbench.io.hashing import sha256_file
from nightbench.io.outdir import Flags, OutputDir, OutputSpec
from nightbench.predictors.files import MARKER, as_2d_prediction
from nightbench.provenance import provenance

Predictor = Callable[[np.ndarray], np.ndarray]
RNW_CHECKPOINT = "rnw-checkpoint"  # spec scheme of released RNW checkpoints (nightbench.models.rnw_release.SCHEME)
# Model sources by spec scheme: each module has predictor_for(spec, device, pred_type) -> (predictor, identity) and
# spec_identity(spec, pred_type) (docs/evaluation.md, "Model sources").
MODEL_SOURCES = {"hf": "nightbench.predictors.zoo", "monodepth2": "nightbench.predictors.monodepth2"}


def _model_source(spec: str):
    """The module serving a model-source spec (``hf:...``, ``monodepth2:...``), or None for any other spec."""
    scheme, sep, _ = spec.partition(":")
    if not sep or scheme not in MODEL_SOURCES:
        return None
    try:
        return importlib.import_module(MODEL_SOURCES[scheme])
    except ImportError as exc:
        raise NightbenchError(f"cannot load {scheme}: models: torch is unavailable ({exc})", spec) from None


def load_predictor(spec: str, device: str = "cpu", pred_type: str | None = None) -> Predictor:
    """Resolve ``spec`` (``module:function``, a checkpoint path, ``rnw-checkpoint:PATH``, ``hf:MODEL`` or
    ``monodepth2:DIR``) to a callable rgb -> depth; ``pred_type`` tells a model source whose config does not say it
    what its model outputs (``depth`` or ``disparity``)."""
    if spec.startswith(RNW_CHECKPOINT + ":"):
        return _released_predictor(spec, device)
    source = _model_source(spec)
    if source is not None:
        return source.predictor_for(spec, device, pred_type)[0]
    path = Path(spec)
    if path.is_file() or path.suffix in (".pt", ".pth", ".ckpt"):
        if not path.is_file():
            raise NightbenchError("checkpoint file does not exist", path)
        try:
            from nightbench.models.inference import predictor_from_checkpoint
        except ImportError as exc:
            raise NightbenchError(f"cannot load checkpoints: nightbench.models.inference is unavailable ({exc})",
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


def _released_predictor(spec: str, device: str) -> Predictor:
    """A released RNW checkpoint's predictor (``nightbench.models.rnw_release``)."""
    try:
        from nightbench.models.rnw_release import predictor_from_spec
    except ImportError as exc:
        raise NightbenchError(f"cannot load RNW checkpoints: the train extra (torch) is unavailable ({exc})",
                              spec) from None
    return predictor_from_spec(spec, device)


def _spec_identity(spec: str, pred_type: str | None = None) -> dict:
    """What identifies the model in ``.predict.json``: the spec, and for a file its resolved path and SHA-256 (a model
    source's name, revision or file hashes, and output type)."""
    source = _model_source(spec)
    if source is not None:
        return source.spec_identity(spec, pred_type)
    if spec.startswith(RNW_CHECKPOINT + ":"):
        try:
            from nightbench.models.rnw_release import parse_spec
        except ImportError:
            return {"model": spec}
        file, test = parse_spec(spec)
        if file.is_file():
            return {"model": f"{RNW_CHECKPOINT}:{test + ':' if test else ''}{file.resolve()}",
                    "sha256": sha256_file(file)}
        return {"model": spec}
    path = Path(spec)
    if path.is_file():
        return {"model": str(path.resolve()), "sha256": sha256_file(path)}
    return {"model": spec}


def resize_depth(depth: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """A depth map (h, w) resized to ``size`` = (width, height) by nearest neighbour: the rule of both RNW protocols,
    so a map resized to the protocol's GT crop scores exactly as the network's own output would."""
    import cv2

    return cv2.resize(np.ascontiguousarray(depth, dtype=np.float32), tuple(size), interpolation=cv2.INTER_NEAREST)


def flip_ramp(width: int) -> np.ndarray:
    """monodepth2's post-processing weight (width,) float32: m(x) = 1 - clamp(20 (x - 0.05), 0, 1) with
    x = column / (width - 1) (torch.linspace(0, 1, W) as md4all's utils/depth.py post_process_inv_depth)."""
    x = np.linspace(0.0, 1.0, width, dtype=np.float32) if width > 1 else np.zeros(1, np.float32)
    return (np.float32(1.0) - np.clip(np.float32(20.0) * (x - np.float32(0.05)), 0.0, 1.0)).astype(np.float32)


def flip_average(disp: np.ndarray, disp_flipped: np.ndarray) -> np.ndarray:
    """Blend a disparity (h, w) with the disparity of the mirrored image, mirrored back (``disp_flipped``), as
    md4all and monodepth2 do: m̂·d + m·d̂ + (1 - m - m̂)·(d + d̂)/2 with the ramp m of :func:`flip_ramp` and m̂ its
    mirror. The left edge takes the flipped pass (whose view of it is not cut off), the right edge the plain one."""
    m = flip_ramp(disp.shape[1])[None, :]
    m_hat = m[:, ::-1]
    mean = np.float32(0.5) * (disp + disp_flipped)
    return (m_hat * disp + m * disp_flipped + (np.float32(1.0) - m - m_hat) * mean).astype(np.float32)


def flip_averaged(predictor: Predictor) -> Predictor:
    """A predictor whose depth is 1 / :func:`flip_average` of the disparities 1 / depth of ``predictor`` on the image
    and on its mirror. Exact for disparity outputs mapped to depth by an affine disparity (RNW's and monodepth2's
    disp_to_depth): the blend weights sum to 1, so blending depth's inverse equals blending the raw disparity."""
    def run(rgb: np.ndarray) -> np.ndarray:
        d = np.float32(1.0) / np.asarray(predictor(rgb), dtype=np.float32)
        d_flip = np.float32(1.0) / np.asarray(predictor(np.ascontiguousarray(rgb[:, ::-1])), dtype=np.float32)
        if d_flip.shape != d.shape:
            raise NightbenchError(f"the model's output on the mirrored image is {d_flip.shape}, not {d.shape}")
        return (np.float32(1.0) / flip_average(d, np.ascontiguousarray(d_flip[:, ::-1]))).astype(np.float32)

    return run


@dataclass(frozen=True)
class PredictionRun:
    """What :func:`predict_into` did: the prediction folder, how many files it wrote, and whether it found the same
    predictions finished and kept them (:attr:`nightbench.io.outdir.OutputDir.kept`)."""

    out: Path
    written: int
    kept: bool


def _prediction_output(out: Path, ids: list[str]) -> OutputSpec:
    """The prediction folder under the one output-folder policy: ``.predict.json`` (the model, dataset, split and
    options) is the record, written last; finished when every id of the split has its file."""
    return OutputSpec(what="set of predictions", record=MARKER, owned=("*.npy",),
                      finished=lambda record: all((out / f"{i}.npy").is_file() for i in ids),
                      parameters_of=lambda record: {k: v for k, v in record.items() if k != "provenance"})


def predict_split(spec: str, dataset: Dataset, split: str, out_dir: str | Path, device: str = "cpu",
                  force: bool = False, progress: bool = True, resize_to: tuple[int, int] | None = None,
                  flip_average: bool = False, pred_type: str | None = None) -> Path:
    """:func:`predict_into`, returning the prediction folder."""
    return predict_into(spec, dataset, split, out_dir, device, force, progress, resize_to, flip_average,
                        pred_type).out


def predict_into(spec: str, dataset: Dataset, split: str, out_dir: str | Path, device: str = "cpu",
                 force: bool = False, progress: bool = True, resize_to: tuple[int, int] | None = None,
                 flip_average: bool = False, pred_type: str | None = None) -> PredictionRun:
    """Predict depth for every frame of ``split`` into ``out_dir/<id>.npy`` (float32 (h, w) metres), at the model's
    resolution or resized to ``resize_to`` = (width, height) (:func:`resize_depth`; e.g. to the GT crop for a network
    trained on the crop squeezed to another aspect, which the protocols' aspect check would refuse as it is).

    ``flip_average``: :func:`flip_averaged` (at the model's resolution, before any resize). The folder follows the
    one output-folder policy (docs/architecture.md) with ``--resume`` always on: an interrupted run of the same
    model, dataset, split and options is continued (files already written are kept), a finished one is kept as it
    is; another model's is refused unless ``force`` (then what nightbench wrote there is deleted first), and a
    folder of files nightbench did not write is refused.
    """
    out = Path(out_dir)
    ids = dataset.split_ids(split)
    ident = _identity(spec, dataset, split, resize_to, flip_average, pred_type)
    flags = Flags(resume=True, force=force, resume_flag=None)
    with OutputDir(out, _prediction_output(out, ids), ident, flags) as folder:
        if folder.kept:  # the caller reports it (nightbench predict prints one line)
            return PredictionRun(out, 0, True)
        predictor = load_predictor(spec, device, pred_type)
        if flip_average:
            predictor = flip_averaged(predictor)
        todo = [i for i in ids if not (out / f"{i}.npy").is_file()]
        _predict_files(predictor, spec, dataset, todo, out, Crop.from_box(ident.get("input_crop")), ident["resize_to"],
                       progress)
        folder.write_record({**ident, "provenance": provenance("nightbench predict", {
            "spec": spec, "split": split, "resize_to": ident["resize_to"], "flip_average": bool(flip_average)})})
    return PredictionRun(out, len(todo), False)


def _identity(spec: str, dataset: Dataset, split: str, resize_to: tuple[int, int] | None, flip_average: bool,
              pred_type: str | None) -> dict[str, Any]:
    """What ``.predict.json`` records and a continued run must match: the model's identity, the dataset's, the
    split and the options. A model source (hf:, monodepth2:) predicts on what it is given: it gets the dataset's
    train crop (RobotCar's protocol crop), so that its output covers the scored GT crop; the bundled and released
    RNW models crop themselves, entry points get the stored image."""
    crop = dataset.train_crop if _model_source(spec) is not None else None
    return {**_spec_identity(spec, pred_type), "dataset": dataset.identity(), "split": split,
            "resize_to": None if resize_to is None else [int(v) for v in resize_to],
            **({"input_crop": crop.as_dict()} if crop else {}),
            **({"flip_average": True} if flip_average else {})}  # absent when off: earlier markers stay valid


def _predict_files(predictor: Predictor, spec: str, dataset: Dataset, ids: list[str], out: Path,
                   crop: Crop | None, resize_to: list[int] | None, progress: bool) -> None:
    """One ``<id>.npy`` per id, each written atomically."""
    from tqdm import tqdm

    for fid in tqdm(ids, desc="predict", unit="img", disable=not progress, file=None):
        rgb = dataset.load_image(fid)
        if crop:
            rgb = np.ascontiguousarray(crop.apply(rgb))
        try:
            depth = predictor(rgb)
        except NightbenchError:
            raise
        except Exception as exc:
            raise NightbenchError(f"predictor failed on '{fid}' ({type(exc).__name__}: {exc})", spec) from exc
        depth = as_2d_prediction(depth, fid, spec)
        if resize_to is not None:
            depth = resize_depth(depth, tuple(resize_to))
        atomic.write_npy(out / f"{fid}.npy", depth.astype(np.float32))
