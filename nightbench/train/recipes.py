"""Training recipes: YAML files (``recipes/rc.yaml``, ``recipes/ns.yaml``) plus ``key=value`` overrides.

The two training stages: ``day`` trains the released ``mono2_*_day`` model (MCIE as the recipe says, SBM and PBR
off, the recipe's ``day`` keys applied); ``rnw`` trains with the components the recipe enables, and ``ABLATIONS``
names the paper's ablation rows.
"""

from __future__ import annotations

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
    recipe = load_recipe(name_or_path)
    day_keys = recipe.pop("day", None) or {}
    if not isinstance(day_keys, dict):
        raise NightbenchError("the recipe's 'day' entry must be a mapping of keys for the day stage")
    if mode not in ("day", "rnw"):
        raise NightbenchError(f"unknown training mode '{mode}' (day or rnw)")
    if ablation is not None:
        if mode != "rnw":
            raise NightbenchError("ablation flags apply to 'train rnw' only")
        if ablation not in ABLATIONS:
            raise NightbenchError(f"unknown ablation '{ablation}' (choose {', '.join(ABLATIONS)})")
        recipe.update(ABLATIONS[ablation])
    if mode == "day":
        unknown = sorted(set(day_keys) - set(recipe))
        if unknown:
            raise NightbenchError(f"unknown recipe key(s) in the 'day' entry: {', '.join(unknown)}")
        recipe.update(day_keys)
    recipe = apply_overrides(recipe, overrides)
    if mode == "day":
        recipe.update(DAY_SWITCHES)
    recipe["mode"] = mode
    recipe["ablation"] = ablation
    return recipe
