"""Hugging Face depth-estimation models as nightbench predictors: ``--model hf:ORG/NAME[@REVISION]`` (from the user's
Hugging Face cache, never downloaded here) or ``--model hf:LOCAL_DIR`` (a ``save_pretrained`` folder).

Any model that ``transformers``' AutoImageProcessor + AutoModelForDepthEstimation load (Depth Anything V1/V2, DPT,
ZoeDepth, GLPN, Depth Pro, ...) runs on one RGB image at a time: the image processor of the model prepares it, the
network predicts, and the processor's own ``post_process_depth_estimation`` resizes the output to the image's size
(H, W) (ZoeDepth: after removing its padding; Depth Pro: with its field of view). No remote code is run
(``trust_remote_code=False``); weights load from safetensors where the model offers them, else from
``pytorch_model.bin`` read weights-only.

What the model outputs (:data:`OUTPUTS`) is read from its config where the config says so (Depth Anything's
``depth_estimation_type``: ``relative`` is relative disparity, ``metric`` is metric depth; ZoeDepth and GLPN are
metric by construction; Depth Pro is metric with its field-of-view head, relative depth without), otherwise given by
the user (``pred_type``, the CLI's ``--pred-type``, or ``?output=TYPE`` in the spec: ``depth`` means relative
depth, ``disparity`` relative disparity). The predictor returns depth-like values, float32 (H, W): the output itself
for depth outputs, 1 / disparity for disparity outputs (so a protocol's ``affine_disparity`` fit on 1 / prediction
fits the model's own disparity). Values that are not positive (a ReLU head's zeros, a bicubic resize's undershoot)
are raised to :data:`FLOOR` times the map's largest value before any inversion. The identity (:func:`spec_identity`)
records the model, its revision (the cache's commit) and the SHA-256 of its files, the output type and where it came
from, and the processor's input size.
"""

from __future__ import annotations

import inspect
import json
import re
from pathlib import Path
from typing import Any

import numpy as np

from nightbench.errors import NightbenchError
from nightbench.io.hashing import sha256_file

SCHEME = "hf"
EXTRA = "pip install 'nightbench[zoo]'"
OUTPUTS = ("metric-depth", "relative-depth", "relative-disparity")
ALIASES = {"depth": "relative-depth", "disparity": "relative-disparity"}  # --pred-type's words, for silent configs
COMPATIBLE = {"depth": {"metric-depth", "relative-depth"}, "disparity": {"relative-disparity"}}
FLOOR = 1e-3  # non-positive raw values -> FLOOR x the map's maximum (1e-6 when no value is positive)
HASHED_SUFFIXES = (".json", ".safetensors", ".bin")  # the files transformers reads from a model folder
HUB_ID = re.compile(r"^[\w][\w.-]*/[\w][\w.-]*$")
_HASHES: dict[tuple[str, int, int], str] = {}


def parse_options(text: str, allowed: tuple[str, ...], spec: str) -> tuple[str, dict[str, str]]:
    """``TARGET?key=value&key=value`` -> (TARGET, {key: value}); a key outside ``allowed`` is an error."""
    target, sep, query = text.partition("?")
    options: dict[str, str] = {}
    for item in query.split("&") if sep else []:
        key, eq, value = item.partition("=")
        if not eq or key not in allowed or not value:
            raise NightbenchError(f"model option '{item}' is not one of {', '.join(k + '=...' for k in allowed)}",
                                  spec)
        options[key] = value
    return target, options


def file_hashes(directory: Path, names: list[str]) -> dict[str, str]:
    """{name: SHA-256} of ``directory/name`` (symlinks followed), cached per (path, size, mtime) in the process."""
    out = {}
    for name in sorted(names):
        path = (directory / name).resolve()
        st = path.stat()
        key = (str(path), st.st_size, st.st_mtime_ns)
        if key not in _HASHES:
            _HASHES[key] = sha256_file(path)
        out[name] = _HASHES[key]
    return out


def _transformers():
    """The ``transformers`` module, or a one-line error naming the optional extra."""
    try:
        import transformers
    except ImportError:
        raise NightbenchError(f"Hugging Face depth models need the 'zoo' extra (transformers, safetensors): "
                              f"{EXTRA}") from None
    return transformers


def resolve(spec: str) -> tuple[Path, str | None, str, dict[str, str]]:
    """``hf:`` spec -> (model folder, revision (the cache's commit; None for a local folder), display name,
    options). A Hub model must already be in the Hugging Face cache: nothing is downloaded."""
    if not spec.startswith(SCHEME + ":"):
        raise NightbenchError(f"not an '{SCHEME}:' model spec", spec)
    target, options = parse_options(spec[len(SCHEME) + 1:], ("output",), spec)
    if target and Path(target).expanduser().is_dir():
        folder = Path(target).expanduser().resolve()
        return folder, None, str(folder), options
    name, _, revision = target.partition("@")
    if not HUB_ID.match(name) or Path(target).is_absolute() or target.startswith((".", "~")):
        raise NightbenchError("an hf: model is ORG/NAME[@REVISION] (in the Hugging Face cache) or an existing "
                              "local model directory", spec)
    _transformers()
    from huggingface_hub import snapshot_download

    try:
        folder = Path(snapshot_download(name, revision=revision or None, local_files_only=True))
    except Exception:
        rev = f" --revision {revision}" if revision else ""
        raise NightbenchError(f"Hugging Face model '{name}'{' at ' + revision if revision else ''} is not in the "
                              f"local cache and nothing is downloaded here; fetch it first: huggingface-cli download "
                              f"{name}{rev}", spec) from None
    return folder, folder.name, name, options


def config_output(config: Any) -> str | None:
    """What the model's config says it outputs (one of :data:`OUTPUTS`), or None when it does not say."""
    kind = getattr(config, "depth_estimation_type", None)
    if kind == "metric":
        return "metric-depth"
    if kind == "relative":
        return "relative-disparity"  # Depth Anything's relative head: affine-invariant inverse depth
    if config.model_type in ("zoedepth", "glpn"):
        return "metric-depth"
    if config.model_type == "depth_pro":
        return "metric-depth" if getattr(config, "use_fov_model", False) else "relative-depth"
    return None


def choose_output(said: str | None, given: str | None, spec: str) -> tuple[str, str]:
    """(output type, where it came from: 'config' or 'user') from the config's word and the user's."""
    if given is not None and given not in OUTPUTS and given not in ALIASES:
        raise NightbenchError(f"unknown output type '{given}' (one of {', '.join((*ALIASES, *OUTPUTS))})", spec)
    if said is None:
        if given is None:
            raise NightbenchError("the model's config does not say whether it predicts depth or disparity: give "
                                  "--pred-type depth|disparity (or ?output=relative-disparity etc. in the spec)", spec)
        return ALIASES.get(given, given), "user"
    if given is not None and said not in COMPATIBLE.get(given, {given}):
        raise NightbenchError(f"the model's config says it predicts {said}, not {given}", spec)
    return said, "config"


def _config(folder: Path, spec: str) -> Any:
    """The model's config (``config.json``), checked to be a depth-estimation model."""
    transformers = _transformers()
    from transformers.models.auto.modeling_auto import MODEL_FOR_DEPTH_ESTIMATION_MAPPING_NAMES as DEPTH_MODELS

    try:
        config = transformers.AutoConfig.from_pretrained(folder, local_files_only=True, trust_remote_code=False)
    except Exception as exc:
        raise NightbenchError(f"not a readable Hugging Face model folder: {str(exc).splitlines()[0][:200]}",
                              folder) from None
    if config.model_type not in DEPTH_MODELS:
        raise NightbenchError(f"not a depth-estimation model: model_type '{config.model_type}' (transformers' "
                              f"depth models: {', '.join(DEPTH_MODELS)})", spec)
    return config


def _processor_summary(folder: Path) -> dict:
    """The input side of ``preprocessor_config.json``: processor class and the size the network sees."""
    path = folder / "preprocessor_config.json"
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        raise NightbenchError("no readable preprocessor_config.json (the image processor of the model)",
                              path) from None
    keys = ("image_processor_type", "size", "keep_aspect_ratio", "ensure_multiple_of", "do_pad")
    return {k: data[k] for k in keys if k in data}


def spec_identity(spec: str, pred_type: str | None = None) -> dict:
    """What identifies an ``hf:`` model in the predictions' provenance (no network built): model name, revision,
    SHA-256 of its files, model type, output type and its source, processor input size."""
    folder, revision, name, options = resolve(spec)
    if pred_type is not None and "output" in options and pred_type != options["output"]:
        raise NightbenchError(f"--pred-type {pred_type} and output={options['output']} disagree", spec)
    config = _config(folder, spec)
    output, source = choose_output(config_output(config), options.get("output", pred_type), spec)
    names = [p.name for p in folder.iterdir() if p.is_file() and p.suffix in HASHED_SUFFIXES
             and not p.name.startswith(".")]
    return {"model": f"{SCHEME}:{name}", "revision": revision, "files": file_hashes(folder, names),
            "model_type": config.model_type, "architecture": (config.architectures or [None])[0],
            "output": output, "output_from": source, "input": _processor_summary(folder)}


def positive(values: np.ndarray) -> np.ndarray:
    """float32 copy with values below FLOOR x max raised to it (max <= 0: 1e-6), so 1 / values is finite."""
    top = float(np.nanmax(values)) if values.size else 0.0
    floor = np.float32(FLOOR * top if top > 0 else 1e-6)
    return np.maximum(values.astype(np.float32), floor)


class HFDepthPredictor:
    """Callable RGB uint8 (H, W, 3) -> float32 (H, W): depth (metric or relative) or 1 / relative disparity, per
    ``output`` (module docstring). Eval mode, gradients off, one image per call on ``device``."""

    def __init__(self, folder: Path, output: str, device: str = "cpu"):
        import torch

        transformers = _transformers()
        self.folder, self.output, self.device = folder, output, torch.device(device)
        # weights_only=True wherever from_pretrained takes it (4.57 does; its default is True too): a .bin is never
        # unpickled beyond tensors; safetensors files, preferred when present, hold tensors only
        safe = ({"weights_only": True} if "weights_only" in
                inspect.signature(transformers.PreTrainedModel.from_pretrained).parameters else {})
        try:
            self.processor = transformers.AutoImageProcessor.from_pretrained(folder, local_files_only=True,
                                                                             use_fast=False)
            model = transformers.AutoModelForDepthEstimation.from_pretrained(
                folder, local_files_only=True, trust_remote_code=False, use_safetensors=None, **safe)
        except Exception as exc:
            raise NightbenchError(f"cannot load the model ({type(exc).__name__}: "
                                  f"{str(exc).splitlines()[0][:200] if str(exc) else ''})", folder) from None
        self.model = model.to(self.device).eval()
        post = getattr(self.processor, "post_process_depth_estimation", None)
        self.post = post
        self.post_takes_source = post is not None and "source_sizes" in inspect.signature(post).parameters

    def raw(self, rgb: np.ndarray):
        """The model's output for one image at the image's size: a (H, W) float tensor on the CPU."""
        import torch
        from PIL import Image

        size = rgb.shape[:2]
        inputs = self.processor(images=Image.fromarray(rgb), return_tensors="pt")
        with torch.no_grad():
            outputs = self.model(**{k: v.to(self.device) for k, v in inputs.items()})
            if self.post is None:
                out = torch.nn.functional.interpolate(outputs.predicted_depth[:, None], size=size, mode="bilinear",
                                                      align_corners=False)[0, 0]
            else:
                kwargs = {"source_sizes": [size]} if self.post_takes_source else {}
                out = self.post(outputs, target_sizes=[size], **kwargs)[0]["predicted_depth"]
        return out.reshape(size).float().cpu()

    def __call__(self, rgb: np.ndarray) -> np.ndarray:
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
            raise NightbenchError(f"predictor expects an RGB uint8 (H, W, 3) image, got {rgb.dtype} {rgb.shape}",
                                  self.folder)
        values = positive(self.raw(np.ascontiguousarray(rgb)).numpy())
        if self.output == "relative-disparity":
            return (np.float32(1.0) / values).astype(np.float32)
        return values


def predictor_for(spec: str, device: str = "cpu", pred_type: str | None = None) -> tuple[HFDepthPredictor, dict]:
    """``hf:ORG/NAME[@REVISION]`` or ``hf:LOCAL_DIR`` (optionally ``?output=TYPE``) -> (predictor, identity).
    ``pred_type`` (``depth``/``disparity`` or one of :data:`OUTPUTS`) is needed where the config is silent."""
    identity = spec_identity(spec, pred_type)
    folder, _, _, _ = resolve(spec)
    return HFDepthPredictor(folder, identity["output"], device), identity
