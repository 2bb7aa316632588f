"""Decide what an NS-Night / NS-Day build contains, from the devkit's tables alone (no image or LiDAR is opened).

A preset picks the scenes of one condition (:func:`nightbench.readers.nuscenes.scene_condition`); training scenes
come from ``--train-scenes`` (scene tokens or names, e.g. RNW's published ``*_train_split.txt``) or, without it,
from the devkit's official split (``train`` / ``mini_train``); every other selected scene forms the test pool. Test
frames are the CAM_FRONT key frames of the test pool, or the frames a ``--test-split`` file names.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from nightbench.datasets.splits import numbered_ids
from nightbench.errors import NightbenchError
from nightbench.readers import nuscenes as nsr

PRESETS = {"ns-night": "night", "ns-day": "day"}


@dataclass(frozen=True)
class SweepRef:
    """One LIDAR_TOP sweep used for a test frame's GT: its file, token, timestamp (us) and ``T_cam_lidar``
    (4x4 float64, the devkit's chain fused)."""

    path: Path
    token: str
    timestamp: int
    T_cam_lidar: np.ndarray = field(repr=False)


@dataclass(frozen=True)
class PlannedFrame:
    """One CAM_FRONT frame to write: id (file basename), scene, time (us), source image, full-size 3x3 K, the
    LiDAR sweeps of its GT (test frames) and the camera's height above the ground (the ego frame's z = 0)."""

    id: str
    token: str
    scene_token: str
    scene_name: str
    timestamp: int
    is_key_frame: bool
    image: Path
    K: np.ndarray = field(repr=False)
    width: int
    height: int
    sweeps: tuple[SweepRef, ...] = ()
    camera_height: float = 1.5  # metres above the ego frame's ground plane (from the camera's calibration)


@dataclass
class BuildPlan:
    """Everything a build writes: training scenes with their frames (time order) and the test frames."""

    preset: str
    condition: str
    train_scenes: list[dict]
    test_scenes: list[dict]
    train_frames: dict[str, list[PlannedFrame]]  # scene token -> frames in time order
    test_frames: list[PlannedFrame]
    test_source: str  # "key frames of the test scenes" or the --test-split file

    def summary(self) -> dict:
        """Counts of scenes and frames (what docs/builder_nuscenes.md reports per preset)."""
        n_train = sum(len(v) for v in self.train_frames.values())
        return {"preset": self.preset, "condition": self.condition,
                "train_scenes": len(self.train_scenes), "test_scenes": len(self.test_scenes),
                "train_frames": n_train,
                "train_key_frames": sum(f.is_key_frame for v in self.train_frames.values() for f in v),
                "test_frames": len(self.test_frames), "test_source": self.test_source}


def read_scene_list(nusc, path: str | Path) -> list[str]:
    """Scene tokens named by a file of scene tokens or scene names (one per line, ``#`` comments)."""
    by_token = {s["token"]: s["token"] for s in nusc.scene}
    by_name = {s["name"]: s["token"] for s in nusc.scene}
    tokens = []
    for lineno, text in numbered_ids(path, "list file"):
        token = by_token.get(text) or by_name.get(text)
        if token is None:
            raise NightbenchError(f"line {lineno}: '{text}' is neither a scene token nor a scene name of "
                                  f"{nusc.version}", path)
        tokens.append(token)
    return tokens


def resolve_test_split(nusc, path: str | Path, index: dict[str, str] | None = None) -> list[dict]:
    """CAM_FRONT sample_data records named by a test-split file (basenames without extension, from ``samples/``
    or ``sweeps/``), in file order. A name matching no file, or one that is not CAM_FRONT, is an error."""
    index = nsr.basename_index(nusc) if index is None else index
    records, seen = [], set()
    for lineno, name in numbered_ids(path, "list file"):
        stem = Path(name).name.split(".")[0]
        token = index.get(stem)
        if token is None:
            raise NightbenchError(f"line {lineno}: '{name}' matches no sample_data file of {nusc.version}", path)
        rec = nusc.get("sample_data", token)
        if rec["channel"] != nsr.CAMERA:
            raise NightbenchError(f"line {lineno}: '{name}' is a {rec['channel']} file, not {nsr.CAMERA}", path)
        if stem in seen:
            raise NightbenchError(f"line {lineno}: '{name}' is listed twice", path)
        seen.add(stem)
        records.append(rec)
    return records


def default_train_names(version: str) -> set[str]:
    """Scene names of the devkit's official training split for a version (``mini_train`` for v1.0-mini)."""
    from nuscenes.utils.splits import create_splits_scenes

    splits = create_splits_scenes()
    return set(splits["mini_train"] if "mini" in version else splits["train"])


def planned_frame(nusc, dataroot: Path, rec: dict, scene: dict, sweeps: tuple[SweepRef, ...] = ()) -> PlannedFrame:
    return PlannedFrame(id=nsr.frame_id(rec), token=rec["token"], scene_token=scene["token"],
                        scene_name=scene["name"], timestamp=int(rec["timestamp"]),
                        is_key_frame=bool(rec["is_key_frame"]), image=nsr.sample_data_path(dataroot, rec),
                        K=nsr.camera_intrinsic(nusc, rec), width=int(rec["width"]), height=int(rec["height"]),
                        sweeps=sweeps, camera_height=float(nsr.T_ego_sensor(nusc, rec)[2, 3]))


def gt_sweeps(nusc, dataroot: Path, cam: dict, lidar_chain: list[dict], count: int) -> tuple[SweepRef, ...]:
    """The ``count`` LIDAR_TOP sweeps nearest in time to a camera frame (the nearest first: the single-sweep GT
    sweep), each with its fused ``T_cam_lidar``."""
    return tuple(SweepRef(path=nsr.sample_data_path(dataroot, lid), token=lid["token"],
                          timestamp=int(lid["timestamp"]), T_cam_lidar=nsr.T_cam_lidar(nusc, cam, lid))
                 for lid in nsr.sweeps_nearest(lidar_chain, cam["timestamp"], count))


def plan_build(nusc, preset: str, train_scenes: str | Path | None = None, test_split: str | Path | None = None,
               lidar_sweeps: int = 1) -> BuildPlan:
    """Select scenes and frames for ``preset`` (``ns-night`` | ``ns-day``); see the module docstring."""
    if preset not in PRESETS:
        raise NightbenchError(f"unknown preset '{preset}' (choose {', '.join(PRESETS)})")
    if lidar_sweeps < 1:
        raise NightbenchError(f"--lidar-sweeps must be >= 1, got {lidar_sweeps}")
    dataroot = Path(nusc.dataroot)
    condition = PRESETS[preset]
    selected = nsr.scenes_by_condition(nusc, condition)
    if train_scenes is not None:
        wanted = read_scene_list(nusc, train_scenes)
        bad = [t for t in wanted if nsr.scene_condition(nusc.get("scene", t)["description"]) != condition]
        if bad:
            s = nusc.get("scene", bad[0])
            raise NightbenchError(f"training scene {s['name']} ({s['token']}) is not a {condition} scene "
                                  f"(description: '{s['description']}'); {len(bad)} such scene(s)", train_scenes)
        train_tokens = set(wanted)
    else:
        names = default_train_names(nusc.version)
        train_tokens = {s["token"] for s in selected if s["name"] in names}
    train = [s for s in selected if s["token"] in train_tokens]
    test = [s for s in selected if s["token"] not in train_tokens]

    train_frames = {s["token"]: [planned_frame(nusc, dataroot, rec, s)
                                 for rec in nsr.sensor_chain(nusc, s, nsr.CAMERA)] for s in train}

    lidar_chains: dict[str, list[dict]] = {}

    def lidar_chain(scene: dict) -> list[dict]:
        if scene["token"] not in lidar_chains:
            lidar_chains[scene["token"]] = nsr.sensor_chain(nusc, scene, nsr.LIDAR)
        return lidar_chains[scene["token"]]

    if test_split is not None:
        cams = resolve_test_split(nusc, test_split)
        source = str(test_split)
        test_frames = []
        for cam in cams:
            scene = nsr.scene_of(nusc, cam)
            if scene["token"] in train_tokens:
                raise NightbenchError(f"test frame '{nsr.frame_id(cam)}' belongs to training scene {scene['name']} "
                                      f"({scene['token']})", test_split)
            test_frames.append(planned_frame(nusc, dataroot, cam, scene,
                                        gt_sweeps(nusc, dataroot, cam, lidar_chain(scene), lidar_sweeps)))
    else:
        source = "key frames of the test scenes"
        test_frames = [planned_frame(nusc, dataroot, cam, s,
                                     gt_sweeps(nusc, dataroot, cam, lidar_chain(s), lidar_sweeps))
                       for s in test for cam in nsr.key_frames(nusc, s)]
    return BuildPlan(preset=preset, condition=condition, train_scenes=train, test_scenes=test,
                     train_frames=train_frames, test_frames=test_frames, test_source=source)


def table_counts(nusc) -> list[dict]:
    """Per condition (night / day / rain): scenes, CAM_FRONT key frames and all CAM_FRONT frames (key + sweeps),
    and how many scenes/frames fall in the devkit's official train split, from the tables only (no files opened).

    This is what each preset can yield on a version (e.g. v1.0-trainval) before any ``--train-scenes`` choice.
    """
    names = default_train_names(nusc.version)
    cam_frames: dict[str, int] = {}
    key: dict[str, int] = {}
    for rec in nusc.sample_data:
        if rec["channel"] != nsr.CAMERA:
            continue
        scene_token = nusc.get("sample", rec["sample_token"])["scene_token"]
        cam_frames[scene_token] = cam_frames.get(scene_token, 0) + 1
        key[scene_token] = key.get(scene_token, 0) + bool(rec["is_key_frame"])
    rows = []
    for condition in ("night", "day", "rain"):
        scenes = nsr.scenes_by_condition(nusc, condition)
        official = [s for s in scenes if s["name"] in names]
        rows.append({
            "condition": condition,
            "preset": next((p for p, c in PRESETS.items() if c == condition), ""),
            "scenes": len(scenes),
            "cam_front_key_frames": sum(key.get(s["token"], 0) for s in scenes),
            "cam_front_frames": sum(cam_frames.get(s["token"], 0) for s in scenes),
            "official_train_scenes": len(official),
            "official_train_cam_front_frames": sum(cam_frames.get(s["token"], 0) for s in official),
        })
    return rows


def planned_counts(dataroot: str | Path, version: str, preset: str, train_scenes: str | Path | None = None,
                   test_split: str | Path | None = None, lidar_sweeps: int = 1) -> dict:
    """``nightbench build nuscenes --counts``: the scenes/frames per condition and the plan of a build, from the
    tables alone (no image or LiDAR file is opened)."""
    nusc = nsr.open_nuscenes(dataroot, version)
    return {"version": version, "conditions": table_counts(nusc),
            "plan": plan_build(nusc, preset, train_scenes, test_split, lidar_sweeps).summary()}
