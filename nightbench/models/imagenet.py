"""ImageNet initialisation of the encoders through torch.hub, as RNW's released code always starts from it.

The files are the ones RNW's ``components/resnet_backbone.py`` names (torchvision's original ImageNet releases):
``resnet18-5c106cde.pth``, ``resnet34-333f7ec4.pth``, ``resnet50-19c8e357.pth``. They live in the torch hub cache
(``<torch.hub.get_dir()>/checkpoints/``, i.e. ``$TORCH_HOME/hub/checkpoints``); a missing file is downloaded once
from download.pytorch.org and its SHA-256 checked against the 8 hex digits in its name (torch.hub's hash-prefix
rule). A recipe's ``pretrained`` / ``pose_pretrained`` is ``imagenet``, ``none`` or a local file path.
"""

from __future__ import annotations

import sys
from pathlib import Path

import torch

from nightbench.errors import NightbenchError
from nightbench.io.atomic import atomic_path

URL_ROOT = "https://download.pytorch.org/models/"
FILES = {18: "resnet18-5c106cde.pth", 34: "resnet34-333f7ec4.pth", 50: "resnet50-19c8e357.pth"}
IMAGENET, SCRATCH = "imagenet", "none"


def cached_file(num_layers: int) -> Path:
    """Where torch.hub keeps the ImageNet weights of ResNet-``num_layers``."""
    return Path(torch.hub.get_dir()) / "checkpoints" / FILES[num_layers]


def imagenet_file(num_layers: int, progress: bool = True) -> Path:
    """The hub-cached ImageNet ``state_dict`` file of ResNet-``num_layers``, downloaded (hash-checked) if missing.

    Offline and without the file: a one-line error that names the file to place and where."""
    if num_layers not in FILES:
        raise NightbenchError(f"no ImageNet weights for ResNet-{num_layers} (18, 34 or 50)")
    path = cached_file(num_layers)
    if path.is_file():
        return path
    name = FILES[num_layers]
    url = URL_ROOT + name
    prefix = name.rsplit("-", 1)[1].split(".")[0]
    try:
        with atomic_path(path) as tmp:
            torch.hub.download_url_to_file(url, str(tmp), hash_prefix=prefix, progress=progress)
    except Exception as exc:
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise NightbenchError(f"ImageNet weights {name} are not in the torch hub cache and could not be downloaded "
                              f"from {url} ({reason}); place that file there, or pass a local file path, or "
                              f"'{SCRATCH}' to train from scratch", path) from None
    return path


def resolve_pretrained(spec: str | None, num_layers: int, progress: bool = True) -> Path | None:
    """Recipe value -> weights file to load, or None for random initialisation (``none`` / null)."""
    if spec is None or str(spec).lower() == SCRATCH:
        return None
    if str(spec).lower() == IMAGENET:
        return imagenet_file(num_layers, progress)
    return Path(spec)


def warn_scratch(what: str) -> None:
    """The one warning a run from scratch prints: the released code never trains without ImageNet weights."""
    print(f"warning: training {what} from scratch (pretrained: {SCRATCH}); RNW's released code always starts from "
          "ImageNet weights, so results are not comparable to the paper's", file=sys.stderr)
