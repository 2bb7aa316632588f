"""The one owner of nightbench's checkpoint files (``RUN_DIR/best.pt``, ``last.pt``, written by ``nightbench
train``): plain dicts of tensors, numbers and strings (``torch.load(path, weights_only=True)`` reads them without
nightbench), their names, writing, reading, and the networks they hold. It lives with the models, not with the
training code, so that predicting with a checkpoint imports nothing of ``nightbench.train``
(:mod:`nightbench.models.inference`).

Keys: format, nightbench_version, architecture, mode ('day'|'rnw'), recipe, input ({crop, width, height,
source_size}), step, epoch, batch_in_epoch, models {depth, pose[, disc]}, optimizers {g[, d]}, scaler, sbm, pool,
day_bn (the day model's BatchNorm buffers, which ``day_model_bn: batch`` moves), rng, day_model. ``architecture``
names the depth network's definition; checkpoints of an earlier definition are refused with a one-line error
instead of a state_dict mismatch. (The pose network gained the released layout later under the same name: such a
checkpoint still predicts and serves as a day model; resuming it is refused in one line.)
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import torch

from nightbench import __version__
from nightbench.errors import NightbenchError
from nightbench.io.atomic import atomic_path

FORMAT = "nightbench-checkpoint"
BEST_NAME = "best.pt"  # RUN_DIR/best.pt: the final model a run hands on (predict, eval --model)
LAST_NAME = "last.pt"  # RUN_DIR/last.pt: the state a resumed run continues from
ARCHITECTURE = "rnw-release-2021"  # depth net, pose net and discriminator as RNW's released code


def save_checkpoint(path: str | Path, state: dict[str, Any]) -> None:
    """Atomically write a checkpoint dict (temp file, then rename)."""
    state = {"format": FORMAT, "nightbench_version": __version__, "architecture": ARCHITECTURE, **state}
    with atomic_path(path) as tmp:
        torch.save(state, tmp)


def weights_only_failure(exc: Exception) -> tuple[str | None, str]:
    """Why ``torch.load(weights_only=True)`` failed, for a one-line error: (the class it refused to unpickle, or
    None; the first line of the message without terminal colours, or the exception's type)."""
    text = str(exc)
    found = re.search(r"GLOBAL ([\w.]+)", text)
    first = re.sub(r"\x1b\[[0-9;]*m", "", text).strip().splitlines()
    return (found.group(1) if found else None), (first[0] if first else type(exc).__name__)


def read_weights_only(path: Path, what: str, map_location: str | torch.device = "cpu") -> Any:
    """``torch.load(path, weights_only=True)``: tensors and plain containers, never other objects, since a
    checkpoint from elsewhere is untrusted. One-line errors naming the file: ``<what> is missing``, refused (with
    the class it would have unpickled), or unreadable (truncated or another format)."""
    if not path.is_file():
        raise NightbenchError(f"{what} is missing", path)
    try:
        return torch.load(path, map_location=map_location, weights_only=True)
    except Exception as exc:
        refused, first = weights_only_failure(exc)
        if refused:
            raise NightbenchError(f"refused: not loadable as weights only (tensors and plain containers), so it is "
                                  f"not unpickled (it needs the class {refused})", path) from None
        raise NightbenchError(f"cannot read {what} as a PyTorch weights file (truncated or another format: "
                              f"{first})", path) from None


def load_checkpoint(path: str | Path, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """Read a checkpoint written by :func:`save_checkpoint`; one-line errors for missing or foreign files."""
    path = Path(path)
    if path.is_dir():
        path = path / LAST_NAME
    state = read_weights_only(path, "checkpoint file", map_location)
    if not isinstance(state, dict) or state.get("format") != FORMAT:
        raise NightbenchError("not a nightbench checkpoint (no 'format': 'nightbench-checkpoint')", path)
    if state.get("architecture") != ARCHITECTURE:
        raise NightbenchError(f"checkpoint holds networks of another definition ({state.get('architecture')!r}, "
                              f"written by nightbench {state.get('nightbench_version')}); this nightbench trains "
                              f"{ARCHITECTURE!r}: retrain the model", path)
    return state


def build_depth_net(recipe: dict[str, Any]):
    from nightbench.models.depth_net import DepthNet

    scales = tuple(int(s) for s in recipe["scales"])
    return DepthNet(int(recipe["encoder_layers"]), float(recipe["min_depth"]), float(recipe["max_depth"]),
                    scales=scales, input_order=str(recipe["input_order"]))


def build_pose_net(recipe: dict[str, Any]):
    from nightbench.models.pose_net import PoseNet

    return PoseNet(int(recipe["pose_layers"]), float(recipe["pose_scale"]), str(recipe["input_order"]))


def load_depth_net(state: dict[str, Any], path: str | Path):
    """The depth network of a loaded checkpoint (CPU, eval mode); a mismatch is a one-line error naming ``path``."""
    net = build_depth_net(state["recipe"])
    try:
        net.load_state_dict(state["models"]["depth"])
    except (RuntimeError, KeyError) as exc:
        raise NightbenchError(f"depth weights do not fit the recipe's network ({str(exc).splitlines()[0]})",
                              path) from None
    return net.eval()
