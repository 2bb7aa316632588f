"""Evaluation protocols: named, versioned YAML definitions in ``splits/protocols/`` (docs/protocols.md).

A protocol fixes every detail that makes published night-depth numbers differ: the GT crop (centre or a box), how a
prediction is resized to the GT (nearest, OpenCV bilinear or torch's align_corners bilinear, on depth or disparity),
the aspect tolerance, the valid GT range (and whether its upper bound is inclusive), the pixels and the median rule
of the scale, the clip range after scaling, the arithmetic precision of the per-pixel steps, the order of stacked
predictions, the condition groups results are pooled by, and the aggregation. Names carry a version
(``rnw-robotcar@1``); every result embeds the full definition (:meth:`Protocol.definition`), and
:func:`protocol_from_definition` turns an embedded definition back into the protocol that scored it.
"""

from __future__ import annotations

import functools
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from nightbench.errors import NightbenchError
from nightbench.io.structured import read_yaml

PROTOCOL_DIR_ENV = "NIGHTBENCH_PROTOCOL_DIR"
REQUIRED = ("name", "version", "description", "gt_crop", "resize", "min_depth", "max_depth", "scaling",
            "clip_after_scaling", "aggregation")
OPTIONAL = ("dataset_kind", "citation", "notes", "not_comparable_with", "depth_bins", "luminance_bins",
            "aspect_tolerance", "max_inclusive", "median", "median_pixels", "clip", "arithmetic", "pred_order",
            "condition_groups", "superseded_by")
# nearest: OpenCV INTER_NEAREST; bilinear: OpenCV INTER_LINEAR (half-pixel centres);
# bilinear_align_corners: torch's interpolate(mode='bilinear', align_corners=True) in float32 (corner pixels map to
# corner pixels, source coordinate i * (in - 1) / (out - 1)).
RESIZE_METHODS = ("nearest", "bilinear", "bilinear_align_corners")
RESIZE_ON = ("depth", "disparity")
# median: median(gt) / median(pred) per image; none: metric depth as it is; lsq_scale, affine_depth,
# affine_disparity: per-image least-squares fits for relative-depth models (nightbench/metrics/align.py, fit_alignment).
SCALINGS = ("median", "none", "lsq_scale", "affine_depth", "affine_disparity")
AGGREGATIONS = ("per_image_mean",)
CROP_MODES = ("centre", "box")
# mean_of_middle: numpy's median (the mean of the two middle values for an even count); lower: torch.median's (the
# lower of the two).
MEDIANS = ("mean_of_middle", "lower")
# Pixels the median scale is taken over: the valid GT pixels, or every pixel with GT > 0 (ADDS-DepthNet's rule).
MEDIAN_PIXELS = ("valid", "positive_gt")
# float64: differences and ratios in float64, the scale as median(gt) / median(pred) (RNW's numpy scripts);
# float32: every per-pixel step in float32 with the scale applied as (pred * median(gt)) / median(pred) (torch).
ARITHMETICS = ("float64", "float32")
# Row order of a stacked predictions.npy: the split file's order, or the ids sorted (STEPS sorts its test list).
PRED_ORDERS = ("split", "sorted")
DEFAULT_ASPECT_TOLERANCE = 0.01
# Darkness bins: edges in mean Rec.601 luminance (0-255) of the test image inside the protocol crop.
DEFAULT_LUMINANCE_BINS = [0.0, 10.0, 20.0, 30.0, 40.0, 60.0, 80.0, 120.0, 256.0]


def protocol_dir() -> Path:
    """Directory of the shipped protocol files: ``$NIGHTBENCH_PROTOCOL_DIR``, else ``protocols/`` of the
    ``nightbench.splits`` package (the source tree's ``splits/``, installed as package data)."""
    env = os.environ.get(PROTOCOL_DIR_ENV)
    if env:
        return Path(env)
    import nightbench.splits as shipped  # a plain package folder (importlib.resources costs eval ~7 ms of imports)

    return Path(shipped.__file__).parent / "protocols"


def default_depth_bins(min_depth: float, max_depth: float) -> list[float]:
    """Depth-range breakdown edges in metres: 0, 10, 20, 40, 80, ... below ``max_depth``, then ``max_depth``.

    E.g. 40 m -> [0, 10, 20, 40]; 60 m -> [0, 10, 20, 40, 60]; 50 m -> [0, 10, 20, 40, 50].
    """
    edges = [0.0]
    e = 10.0
    while e < max_depth:
        edges.append(e)
        e *= 2
    edges.append(float(max_depth))
    return edges


@dataclass(frozen=True)
class Protocol:
    """One validated protocol. ``gt_crop`` is None or ``{mode: centre|box, width, height[, x, y (box)]
    [, expect_width, expect_height]}``; ``clip`` the [lo, hi] metres clipped to after scaling (None: no clip)."""

    name: str
    version: int
    description: str
    gt_crop: dict | None
    resize_method: str
    resize_domain: str
    min_depth: float
    max_depth: float
    scaling: str
    clip_after_scaling: bool
    aggregation: str
    dataset_kind: str | None = None
    citation: str = ""
    notes: str = ""
    not_comparable_with: tuple[str, ...] = ()
    depth_bins: tuple[float, ...] = field(default=())
    luminance_bins: tuple[float, ...] = field(default=())
    aspect_tolerance: float = DEFAULT_ASPECT_TOLERANCE
    max_inclusive: bool = False
    median: str = "mean_of_middle"
    median_pixels: str = "valid"
    clip: tuple[float, float] | None = None
    arithmetic: str = "float64"
    pred_order: str = "split"
    condition_groups: tuple[str, ...] = ()
    superseded_by: str = ""

    @property
    def id(self) -> str:
        """Versioned name, e.g. ``rnw-robotcar@1``."""
        return f"{self.name}@{self.version}"

    def definition(self) -> dict[str, Any]:
        """The full definition as embedded in results.json (``name`` is the versioned name)."""
        return {
            "name": self.id,
            "base_name": self.name,
            "version": self.version,
            "description": self.description,
            "dataset_kind": self.dataset_kind,
            "gt_crop": None if self.gt_crop is None else dict(self.gt_crop),
            "resize": {"method": self.resize_method, "domain": self.resize_domain},
            "min_depth": self.min_depth,
            "max_depth": self.max_depth,
            "max_inclusive": self.max_inclusive,
            "valid_gt": f"min_depth < gt {'<=' if self.max_inclusive else '<'} max_depth, gt > 0",
            "aspect_tolerance": self.aspect_tolerance,
            "scaling": self.scaling,
            "median": self.median,
            "median_pixels": self.median_pixels,
            "clip_after_scaling": self.clip_after_scaling,
            "clip": None if self.clip is None else list(self.clip),
            "arithmetic": self.arithmetic,
            "pred_order": self.pred_order,
            "aggregation": self.aggregation,
            "condition_groups": list(self.condition_groups),
            "depth_bins": list(self.depth_bins),
            "luminance_bins": list(self.luminance_bins),
            "citation": self.citation,
            "notes": self.notes,
            "not_comparable_with": list(self.not_comparable_with),
            "superseded_by": self.superseded_by,
        }

    def scoring_rules(self) -> dict[str, Any]:
        """The part of :meth:`definition` that decides the numbers (every field but the texts: description,
        citation, notes, not_comparable_with, superseded_by): two results share a protocol when these are equal."""
        texts = {"description", "citation", "notes", "not_comparable_with", "superseded_by", "valid_gt"}
        return {k: v for k, v in self.definition().items() if k not in texts}

    def crop_box(self, width: int, height: int, path: str | Path | None = None) -> tuple[int, int, int, int]:
        """(x, y, w, h) of the GT crop for a GT map of ``width`` x ``height``; the whole map when no crop."""
        if self.gt_crop is None:
            return 0, 0, width, height
        c = self.gt_crop
        ew, eh = c.get("expect_width"), c.get("expect_height")
        if (ew is not None and ew != width) or (eh is not None and eh != height):
            raise NightbenchError(f"GT map is {width}x{height} but protocol {self.id} crops {c['width']}x"
                                  f"{c['height']} from {ew}x{eh} maps", path)
        if c["width"] > width or c["height"] > height:
            raise NightbenchError(f"GT map is {width}x{height}, smaller than protocol {self.id}'s crop "
                                  f"{c['width']}x{c['height']}", path)
        if c["mode"] == "box":
            x, y = int(c["x"]), int(c["y"])
            if x + c["width"] > width or y + c["height"] > height:
                raise NightbenchError(f"GT map is {width}x{height}, too small for protocol {self.id}'s crop box "
                                      f"{c['width']}x{c['height']} at ({x}, {y})", path)
        else:
            x = (width - c["width"]) // 2
            y = (height - c["height"]) // 2
        return x, y, int(c["width"]), int(c["height"])

    def valid_gt(self, gt: np.ndarray) -> np.ndarray:
        """Boolean mask of the valid GT values: ``min_depth < gt < max_depth`` (``<= max_depth`` when
        ``max_inclusive``); NaN is never valid."""
        with np.errstate(invalid="ignore"):
            upper = gt <= self.max_depth if self.max_inclusive else gt < self.max_depth
            return (gt > self.min_depth) & upper

    def in_groups(self, condition: str) -> list[bool]:
        """For each of ``condition_groups``, whether an image labelled ``condition`` belongs to it: ``all`` holds
        every image, any other group the images whose label contains each of the group's ``-``-separated words
        (``night`` pools night-clear and night-rain; ``day-rain`` only day-rain)."""
        words = set(condition.split("-"))
        return [g == "all" or set(g.split("-")) <= words for g in self.condition_groups]


def _check(cond: bool, msg: str, path: Path | str) -> None:
    if not cond:
        raise NightbenchError(f"invalid protocol: {msg}", path)


def _number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def _integer(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


CROP_FIELDS = ("mode", "x", "y", "width", "height", "expect_width", "expect_height")


def _choice(d: dict, key: str, choices: tuple[str, ...], path: Path | str) -> str:
    """``d[key]`` (its first choice when absent), which must be one of ``choices``."""
    value = d.get(key, choices[0])
    _check(value in choices, f"'{key}' must be one of {', '.join(choices)}", path)
    return value


def protocol_from_dict(d: Any, path: Path | str = "<protocol>") -> Protocol:
    """Validate a parsed YAML mapping and build a :class:`Protocol`; one-line errors naming the field."""
    _check_fields(d, path)
    _check_identity(d, path)
    crop = _checked_crop(d["gt_crop"], path)
    rs = _checked_resize(d["resize"], path)
    _check_rules(d, path)
    kind = d.get("dataset_kind")
    _check(kind in (None, "robotcar", "nuscenes"), "'dataset_kind' must be robotcar, nuscenes or absent", path)
    ncw = d.get("not_comparable_with") or []
    _check(isinstance(ncw, list) and all(isinstance(x, str) for x in ncw),
           "'not_comparable_with' must be a list of protocol names", path)
    min_d, max_d = float(d["min_depth"]), float(d["max_depth"])
    bins, lum = _checked_bins(d, min_d, max_d, path)
    for k in ("description", "citation", "notes", "superseded_by"):
        _check(isinstance(d.get(k, ""), str), f"'{k}' must be text", path)
    extra = _optional_rules(d, min_d, max_d, path)
    return Protocol(
        name=d["name"], version=int(d["version"]), description=" ".join(d["description"].split()), gt_crop=crop,
        resize_method=rs["method"], resize_domain=rs["domain"], min_depth=min_d, max_depth=max_d,
        scaling=d["scaling"],
        clip_after_scaling=d["clip_after_scaling"], aggregation=d["aggregation"], dataset_kind=kind,
        citation=" ".join(str(d.get("citation", "")).split()), notes=" ".join(str(d.get("notes", "")).split()),
        not_comparable_with=tuple(ncw), depth_bins=tuple(float(e) for e in bins),
        luminance_bins=tuple(float(e) for e in lum), superseded_by=str(d.get("superseded_by", "")), **extra)


def _check_fields(d: Any, path: Path | str) -> None:
    """A mapping with every required field and no field a protocol does not know."""
    _check(isinstance(d, dict), "the file must hold a YAML mapping", path)
    unknown = sorted(set(d) - set(REQUIRED) - set(OPTIONAL))
    _check(not unknown, f"unknown field(s) {', '.join(unknown)}", path)
    missing = [k for k in REQUIRED if k not in d]
    _check(not missing, f"missing field(s) {', '.join(missing)}", path)


def _check_identity(d: dict, path: Path | str) -> None:
    """The name (no '@', no surrounding spaces), the version (an integer >= 1) and the valid GT depth range."""
    name = d["name"]
    _check(isinstance(name, str) and name and "@" not in name and name.strip() == name,
           "'name' must be a non-empty string without '@' (the version goes in 'version')", path)
    _check(isinstance(d["version"], int) and not isinstance(d["version"], bool) and d["version"] >= 1,
           "'version' must be an integer >= 1", path)
    _check(_number(d["min_depth"]) and _number(d["max_depth"]) and 0 <= d["min_depth"] < d["max_depth"],
           "'min_depth' and 'max_depth' must be numbers with 0 <= min_depth < max_depth", path)


def _checked_crop(crop: Any, path: Path | str) -> dict | None:
    """``gt_crop`` validated (null, or centre / box with positive sizes), its fields in ``CROP_FIELDS`` order."""
    if crop is None:
        return None
    _check(isinstance(crop, dict), "'gt_crop' must be null or a mapping", path)
    bad = sorted(set(crop) - set(CROP_FIELDS))
    _check(not bad, f"unknown gt_crop field(s) {', '.join(bad)}", path)
    _check(crop.get("mode") in CROP_MODES, f"gt_crop.mode must be one of {', '.join(CROP_MODES)}", path)
    for k in ("width", "height"):
        _check(_integer(crop.get(k)) and crop[k] > 0, f"gt_crop.{k} must be a positive integer", path)
    for k in ("expect_width", "expect_height"):
        _check(crop.get(k) is None or (_integer(crop[k]) and crop[k] > 0),
               f"gt_crop.{k} must be a positive integer", path)
    box = crop["mode"] == "box"
    for k in ("x", "y"):
        _check((_integer(crop.get(k)) and crop[k] >= 0) if box else k not in crop,
               f"gt_crop.{k} must be an integer >= 0 with mode box (and absent with mode centre)", path)
    return {k: crop[k] for k in CROP_FIELDS if k in crop}


def _checked_resize(rs: Any, path: Path | str) -> dict:
    """``resize`` validated: exactly a known method and a known domain."""
    _check(isinstance(rs, dict) and set(rs) == {"method", "domain"},
           "'resize' must be {method: nearest|bilinear, domain: depth|disparity}", path)
    _check(rs["method"] in RESIZE_METHODS, f"resize.method must be one of {', '.join(RESIZE_METHODS)}", path)
    _check(rs["domain"] in RESIZE_ON, f"resize.domain must be one of {', '.join(RESIZE_ON)}", path)
    return rs


def _check_rules(d: dict, path: Path | str) -> None:
    """The scaling, the clip switch and the aggregation are known values."""
    _check(d["scaling"] in SCALINGS, f"'scaling' must be one of {', '.join(SCALINGS)}", path)
    _check(isinstance(d["clip_after_scaling"], bool), "'clip_after_scaling' must be true or false", path)
    _check(d["aggregation"] in AGGREGATIONS, f"'aggregation' must be one of {', '.join(AGGREGATIONS)}", path)


def _checked_bins(d: dict, min_d: float, max_d: float, path: Path | str) -> tuple[list, list]:
    """The depth and luminance bin edges (the defaults when absent), each an increasing list of two numbers or
    more."""
    bins = d.get("depth_bins") or default_depth_bins(min_d, max_d)
    lum = d.get("luminance_bins") or DEFAULT_LUMINANCE_BINS
    for key, edges in (("depth_bins", bins), ("luminance_bins", lum)):
        _check(isinstance(edges, list) and len(edges) >= 2 and all(_number(e) for e in edges)
               and all(a < b for a, b in zip(edges, edges[1:])),
               f"'{key}' must be an increasing list of at least two numbers", path)
    return bins, lum


def _optional_rules(d: dict, min_d: float, max_d: float, path: Path | str) -> dict[str, Any]:
    """The optional scoring rules, validated, as :class:`Protocol` keyword arguments (absent = RNW's behaviour)."""
    tol = d.get("aspect_tolerance", DEFAULT_ASPECT_TOLERANCE)
    _check(_number(tol) and 0 <= tol < 1, "'aspect_tolerance' must be a number in [0, 1)", path)
    inclusive = d.get("max_inclusive", False)
    _check(isinstance(inclusive, bool), "'max_inclusive' must be true or false", path)
    if d["scaling"] in ("lsq_scale", "affine_depth", "affine_disparity"):
        _check(d["clip_after_scaling"], f"scaling {d['scaling']} needs clip_after_scaling: true (a fit can give "
                                        "values outside the valid range, even below 0)", path)
    clip = d.get("clip")
    if clip is None:
        clip = (min_d, max_d) if d["clip_after_scaling"] else None
    else:
        _check(d["clip_after_scaling"], "'clip' needs clip_after_scaling: true", path)
        _check(isinstance(clip, list) and len(clip) == 2 and all(_number(c) for c in clip) and 0 < clip[0] < clip[1],
               "'clip' must be [lo, hi] metres with 0 < lo < hi", path)
    groups = d.get("condition_groups") or []
    _check(isinstance(groups, list) and all(isinstance(g, str) and g and g.strip() == g for g in groups)
           and len(set(groups)) == len(groups), "'condition_groups' must be a list of distinct names", path)
    return {"aspect_tolerance": float(tol), "max_inclusive": inclusive,
            "median": _choice(d, "median", MEDIANS, path),
            "median_pixels": _choice(d, "median_pixels", MEDIAN_PIXELS, path),
            "clip": None if clip is None else (float(clip[0]), float(clip[1])),
            "arithmetic": _choice(d, "arithmetic", ARITHMETICS, path),
            "pred_order": _choice(d, "pred_order", PRED_ORDERS, path),
            "condition_groups": tuple(groups)}


def protocol_from_definition(definition: dict, path: Path | str = "<results>") -> Protocol:
    """The protocol a result was scored under, from the definition embedded in its results.json (fields written by
    an older nightbench take their defaults); the report and the leaderboard apply it through the same code as
    eval."""
    d = dict(definition)
    d["name"] = str(d.get("base_name") or str(d.get("name", "")).split("@")[0])
    keep = set(REQUIRED) | set(OPTIONAL)
    return protocol_from_dict({k: v for k, v in d.items() if k in keep and v is not None or k == "gt_crop"}, path)


def load_protocol_file(path: str | Path) -> Protocol:
    """Load and validate one protocol YAML file."""
    path = Path(path)
    return protocol_from_dict(read_yaml(path, "protocol file"), path)


def available_protocols(directory: str | Path | None = None) -> dict[str, Protocol]:
    """All shipped protocols, keyed by versioned name, sorted."""
    directory = Path(directory) if directory is not None else protocol_dir()
    if not directory.is_dir():
        raise NightbenchError(f"protocol directory does not exist (set ${PROTOCOL_DIR_ENV})", directory)
    files = sorted(directory.glob("*.yaml")) + sorted(directory.glob("*.yml"))
    listing = tuple((str(p), st.st_ino, st.st_size, st.st_mtime_ns, st.st_ctime_ns)
                    for p, st in ((p, p.stat()) for p in files))
    return dict(_protocols_of_listing(listing))


@functools.lru_cache(maxsize=8)
def _protocols_of_listing(listing: tuple[tuple[str, int, int, int, int], ...]) -> tuple[tuple[str, Protocol], ...]:
    """The protocols of the files (path, inode, size, mtime, ctime) of a directory listing, keyed by versioned name
    and sorted: parsed once per process for a listing (``eval --protocol A --protocol B`` resolves each name against
    the same files); a file that is written or replaced changes the listing."""
    found: dict[str, Protocol] = {}
    for path, *_ in listing:
        proto = load_protocol_file(path)
        if proto.id in found:
            raise NightbenchError(f"protocol {proto.id} is defined twice", path)
        found[proto.id] = proto
    return tuple(sorted(found.items()))


def load_protocol(spec: str | Path, directory: str | Path | None = None) -> Protocol:
    """Resolve ``spec``: a YAML path, ``name@version``, or a bare ``name`` (its highest version)."""
    text = str(spec)
    p = Path(text)
    if text.endswith((".yaml", ".yml")) or p.is_file():
        return load_protocol_file(p)
    protos = available_protocols(directory)
    if "@" in text:
        if text in protos:
            return protos[text]
    else:
        versions = [pr for pr in protos.values() if pr.name == text]
        if versions:
            return max(versions, key=lambda pr: pr.version)
    raise NightbenchError(f"unknown protocol '{text}' (available: {', '.join(protos) or 'none'}; "
                          "or pass a path to a protocol .yaml file)", directory or protocol_dir())
