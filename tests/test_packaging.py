"""Packaging: the wheel installs one top-level import package, ``nightbench`` (the source tree's ``cli/`` and
``splits/`` become ``nightbench.cli`` and ``nightbench.splits``), its package list names every package and data
folder of the tree, and an installed wheel runs ``nightbench eval`` (tests/test_demo.py, on the demo's output)."""

from __future__ import annotations

from pathlib import Path

import tomllib

ROOT = Path(__file__).resolve().parents[1]
MAPPED = {"cli": "nightbench.cli", "splits": "nightbench.splits"}


def tree_packages() -> set[str]:
    """Every folder of nightbench/, cli/ and splits/ holding Python or YAML files, as the package it installs as."""
    found = set()
    for top in ("nightbench", *MAPPED):
        for d in [ROOT / top, *(p for p in (ROOT / top).rglob("*") if p.is_dir())]:
            if "__pycache__" in d.parts or not any(f.suffix in (".py", ".yaml") for f in d.iterdir()):
                continue
            rel = d.relative_to(ROOT).parts
            found.add(".".join([MAPPED.get(rel[0], rel[0]), *rel[1:]]))
    return found


def test_the_package_list_names_every_package_of_the_tree_and_no_top_level_but_nightbench():
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())
    setuptools = config["tool"]["setuptools"]
    assert set(setuptools["packages"]) == tree_packages()
    assert all(p == "nightbench" or p.startswith("nightbench.") for p in setuptools["packages"])
    assert setuptools["package-dir"] == {v: k for k, v in MAPPED.items()}
    assert config["project"]["scripts"]["nightbench"] == "nightbench.cli.main:main"
