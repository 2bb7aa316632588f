"""Training recipes: YAML files (``recipes/rc.yaml``, ``recipes/ns.yaml``) plus ``key=value`` overrides.

The two training stages: ``day`` trains the released ``mono2_*_day`` model (MCIE as the recipe says, SBM and PBR
off, the recipe's ``day`` keys applied); ``rnw`` trains with the components the recipe enables, and ``ABLATIONS``
names the paper's ablation rows.
"""

from __future__ import annotations

import dataclasses
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from nightbench.errors import NightbenchError
from nightbench.io.structured import read_yaml

RECIPE_DIR = Path(__file__).resolve().parent / "recipes"

# The paper's ablation rows (Table 3) as component switches.
ABLATIONS: dict[str, dict[str, bool]] = {
    "full": {"pbr": True, "mcie": True, "sbm": True, "pbr_coords": True},
    "pbr-only": {"pbr": True, "mcie": False, "sbm": False, "pbr_coords": True},
    "mcie-only": {"pbr": False, "mcie": True, "sbm": False},
    "sbm-only": {"pbr": False, "mcie": False, "sbm": True},
    "pbr+mcie": {"pbr": True, "mcie": True, "sbm": False, "pbr_coords": True},
    "no-coords": {"pbr": True, "mcie": True, "sbm": True, "pbr_coords": False},
}
DAY_SWITCHES = {"pbr": False, "sbm": False}  # mono2_*_day.yaml: use_equ True, no static mask, no GAN


@dataclass(frozen=True)
class Recipe:
    """A resolved recipe, typed: every key of ``recipes/rc.yaml`` (whose comments say what each does and which
    released config it cites), plus ``mode`` and ``ablation`` that :func:`resolve` sets. Checkpoints and
    ``recipe.yaml`` keep the plain mapping (:meth:`as_dict`); code reads this. Keys with a default were added
    after the first recipes, so the recipes of older checkpoints still load."""

    name: str
    width: int
    height: int
    batch_size: int
    epochs: int
    lr_start: float
    lr: float
    warmup_iters: int
    lr_decay_epochs: list[int]
    lr_decay: float
    encoder_layers: int
    pose_layers: int
    pose_scale: float
    min_depth: float
    max_depth: float
    scales: list[int]
    input_order: str
    pretrained: str | None
    pose_pretrained: str | None
    flip: bool
    smoothness: float
    automask: bool
    mcie: bool
    mcie_sigma: float
    sbm: bool
    sbm_epsilon: float
    sbm_beta: float
    pbr: bool
    pbr_coords: bool
    g_weight: float
    d_weight: float
    pool_size: int
    seed: int
    max_steps: int | None
    num_workers: int
    log_every: int
    preview_every: int
    checkpoint_every: int
    amp: bool
    mode: str = "rnw"
    ablation: str | None = None
    published_world_size: int | None = None
    intrinsics: str = "release"
    day_model_bn: str = "batch"
    image_cache_mb: float = 0.0
    epoch_checkpoint_every: int = 0
    reference_step: bool = False

    @classmethod
    def from_mapping(cls, mapping: dict[str, Any], source: str | Path | None = None) -> Recipe:
        """Check every key and type of ``mapping`` (a one-line error naming the key, and ``source`` when given:
        unknown or misspelt keys, missing keys, wrong types) -> Recipe. Integers are accepted for float keys."""
        hints = typing.get_type_hints(cls)
        unknown = sorted(set(mapping) - set(hints))
        if unknown:
            raise NightbenchError(f"unknown recipe key '{unknown[0]}' (keys: {', '.join(sorted(hints))})", source)
        required = [f.name for f in dataclasses.fields(cls) if f.default is dataclasses.MISSING]
        missing = [k for k in required if k not in mapping]
        if missing:
            raise NightbenchError(f"recipe key '{missing[0]}' is missing", source)
        return cls(**{k: _typed(k, v, hints[k], source) for k, v in mapping.items()})

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def _typed(key: str, value: Any, hint: Any, source: str | Path | None) -> Any:
    """``value`` as the field type ``hint`` (int, float, bool, str, list[int], or one of them | None)."""
    args = typing.get_args(hint)
    if type(None) in args:
        if value is None:
            return None
        hint = next(a for a in args if a is not type(None))
    if typing.get_origin(hint) is list:
        if isinstance(value, list) and all(isinstance(v, int) and not isinstance(v, bool) for v in value):
            return list(value)
    elif hint is float and isinstance(value, (int, float)) and not isinstance(value, bool):
        return float(value)
    elif hint is int and isinstance(value, int) and not isinstance(value, bool):
        return value
    elif hint in (bool, str) and isinstance(value, hint):
        return value
    name = getattr(hint, "__name__", str(hint))
    raise NightbenchError(f"recipe key '{key}' must be {name}, got {value!r}", source)


def available() -> list[str]:
    return sorted(p.stem for p in RECIPE_DIR.glob("*.yaml"))


def load_recipe(name_or_path: str) -> dict[str, Any]:
    """A bundled recipe by name (``rc``, ``ns``) or a YAML file path -> dict."""
    path = Path(name_or_path)
    if not path.suffix:
        path = RECIPE_DIR / f"{name_or_path}.yaml"
        if not path.is_file():
            raise NightbenchError(f"unknown recipe '{name_or_path}' (bundled: {', '.join(available())})")
    recipe = read_yaml(path, "recipe file")
    if not isinstance(recipe, dict):
        raise NightbenchError("recipe must be a YAML mapping", path)
    day_keys = recipe.get("day") or {}
    if not isinstance(day_keys, dict):
        raise NightbenchError("the recipe's 'day' entry must be a mapping of keys for the day stage", path)
    stage = {k: v for k, v in recipe.items() if k != "day"}
    Recipe.from_mapping(stage, path)  # every key and type, with the file named
    Recipe.from_mapping({**stage, **day_keys}, path)
    return recipe


def apply_overrides(recipe: dict[str, Any], overrides: list[str] | tuple[str, ...]) -> dict[str, Any]:
    """Apply ``key=value`` overrides (value parsed as YAML: numbers, booleans, lists, null); unknown keys and
    type changes are errors so a typo never goes unnoticed."""
    out = dict(recipe)
    for item in overrides:
        if "=" not in item:
            raise NightbenchError(f"override '{item}' is not key=value")
        key, text = item.split("=", 1)
        key = key.strip()
        if key not in out:
            raise NightbenchError(f"unknown recipe key '{key}' (keys: {', '.join(sorted(out))})")
        try:
            value = yaml.safe_load(text)
        except yaml.YAMLError:
            raise NightbenchError(f"cannot parse the value of '{key}': {text!r}") from None
        old = out[key]
        if isinstance(old, float) and isinstance(value, str):  # YAML 1.1 reads '1e-4' as text
            try:
                value = float(value)
            except ValueError:
                pass
        if old is not None and value is not None:
            if isinstance(old, bool) != isinstance(value, bool):
                raise NightbenchError(f"recipe key '{key}' expects {type(old).__name__}, got {text!r}")
            if isinstance(old, float) and isinstance(value, int):
                value = float(value)
            elif isinstance(old, int) and isinstance(value, float) and value.is_integer():
                value = int(value)
            if not isinstance(value, type(old)):
                raise NightbenchError(f"recipe key '{key}' expects {type(old).__name__}, got {text!r}")
        out[key] = value
    return out


def resolve(name_or_path: str, overrides: list[str] | tuple[str, ...] = (), mode: str = "rnw",
            ablation: str | None = None) -> dict[str, Any]:
    """Recipe + overrides + stage switches. ``mode`` 'day' applies the recipe's ``day`` keys before the overrides
    and forces SBM/PBR off after them; ``ablation`` (rnw only) applies one of ``ABLATIONS`` before the overrides,
    so ``--set`` still wins."""
    recipe = load_recipe(name_or_path)  # checks the file's keys and types, the 'day' entry's too
    day_keys = recipe.pop("day", None) or {}
    if mode not in ("day", "rnw"):
        raise NightbenchError(f"unknown training mode '{mode}' (day or rnw)")
    if ablation is not None:
        if mode != "rnw":
            raise NightbenchError("ablation flags apply to 'train rnw' only")
        if ablation not in ABLATIONS:
            raise NightbenchError(f"unknown ablation '{ablation}' (choose {', '.join(ABLATIONS)})")
        recipe.update(ABLATIONS[ablation])
    if mode == "day":
        recipe.update(day_keys)
    recipe = apply_overrides(Recipe.from_mapping(recipe).as_dict(), overrides)  # every key can be --set
    if mode == "day":
        recipe.update(DAY_SWITCHES)
    recipe["mode"] = mode
    recipe["ablation"] = ablation
    return Recipe.from_mapping(recipe).as_dict()
