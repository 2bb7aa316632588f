"""Decide what an NS-Night / NS-Day build contains, from the devkit's tables alone (no image or LiDAR is opened).

A preset picks the scenes of one condition (:func:`nightbench.readers.nuscenes.scene_condition`); training scenes
come from ``--train-scenes`` (scene tokens or names, e.g. RNW's published ``*_train_split.txt``) or, without it,
from the devkit's official split (``train`` / ``mini_train``); every other selected scene forms the test pool. Test
frames are the CAM_FRONT key frames of the test pool, or the frames a ``--test-split`` file names.

``ns-md4all`` (:func:`plan_md4all`) is md4all's test set instead: every CAM_FRONT key frame of the devkit's ``val``
scenes (``mini_val`` on v1.0-mini) in sample-table order, each labelled with md4all's condition, and no training part.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from nightbench import facts
from nightbench.datasets.splits import numbered_ids
from nightbench.errors import NightbenchError
from nightbench.readers import nuscenes as nsr

PRESETS = {"ns-night": "night", "ns-day": "day"}
ONLY = (None, "test")  # --only: every part (None), or the test frames and their GT alone
MD4ALL = "ns-md4all"
ALL_PRESETS = (*PRESETS, MD4ALL)
MD4ALL_FRAME_LIST = "md4all val (devkit create_splits_scenes)"
MD4ALL_SIZE = facts.NUSCENES_IMAGE_SIZE  # md4all config/config.py:79-81 DATASET.ORIGINAL_SIZE, its GT maps


@dataclass(frozen=True)
class SweepRef:
    """One LIDAR_TOP sweep used for a test frame's GT: its file, token, timestamp (us) and ``T_cam_lidar``
    (4x4 float64, the devkit's chain fused)."""

    path: Path
    token: str
    timestamp: int
    T_cam_lidar: np.ndarray = field(repr=False)
    devkit_chain: tuple = field(default=(), repr=False)  # ns-md4all: the devkit's steps (readers.devkit_point_chain)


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
    condition: str = ""  # ns-md4all: md4all's label of the scene (day-clear, day-rain, night-clear, night-rain)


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
    scene_split: str = ""  # ns-md4all: the devkit split of the test scenes (val / mini_val)
    training: bool = True  # False for ns-md4all, --only test and the test-only default below: a test set only
    test_only_reason: str = ""  # why a build with the default options is test-only (empty: it is not)

    def summary(self) -> dict:
        """Counts of scenes and frames (what docs/builder_nuscenes.md reports per preset); ns-md4all adds the
        frames per condition label and the devkit split."""
        n_train = sum(len(v) for v in self.train_frames.values())
        out = {"preset": self.preset, "condition": self.condition,
               "train_scenes": len(self.train_scenes), "test_scenes": len(self.test_scenes),
               "train_frames": n_train,
               "train_key_frames": sum(f.is_key_frame for v in self.train_frames.values() for f in v),
               "test_frames": len(self.test_frames), "test_source": self.test_source}
        if not self.training:
            out["training"] = False
        if self.test_only_reason:
            out["test_only_reason"] = self.test_only_reason
        if self.scene_split:
            out.update({"scene_split": self.scene_split,
                        "test_conditions": condition_counts(f.condition for f in self.test_frames)})
        return out


def condition_counts(labels) -> dict[str, int]:
    """How many of ``labels`` carry each of md4all's four condition labels (all four keys, md4all's order)."""
    labels = list(labels)
    return {label: labels.count(label) for label in nsr.MD4ALL_LABELS}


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


def planned_frame(nusc, dataroot: Path, rec: dict, scene: dict, sweeps: tuple[SweepRef, ...] = (),
                  condition: str = "") -> PlannedFrame:
    return PlannedFrame(id=nsr.frame_id(rec), token=rec["token"], scene_token=scene["token"],
                        scene_name=scene["name"], timestamp=int(rec["timestamp"]),
                        is_key_frame=bool(rec["is_key_frame"]), image=nsr.sample_data_path(dataroot, rec),
                        K=nsr.camera_intrinsic(nusc, rec), width=int(rec["width"]), height=int(rec["height"]),
                        sweeps=sweeps, camera_height=float(nsr.T_ego_sensor(nusc, rec)[2, 3]), condition=condition)


def gt_sweeps(nusc, dataroot: Path, cam: dict, lidar_chain: list[dict], count: int) -> tuple[SweepRef, ...]:
    """The ``count`` LIDAR_TOP sweeps nearest in time to a camera frame (the nearest first: the single-sweep GT
    sweep), each with its fused ``T_cam_lidar``."""
    return tuple(SweepRef(path=nsr.sample_data_path(dataroot, lid), token=lid["token"],
                          timestamp=int(lid["timestamp"]), T_cam_lidar=nsr.T_cam_lidar(nusc, cam, lid))
                 for lid in nsr.sweeps_nearest(lidar_chain, cam["timestamp"], count))


def plan_build(nusc, preset: str, train_scenes: str | Path | None = None, test_split: str | Path | None = None,
               lidar_sweeps: int = 1, only: str | None = None) -> BuildPlan:
    """Select scenes and frames for ``preset`` (``ns-night`` | ``ns-day`` | ``ns-md4all``); see the module
    docstring. ``only="test"``: the test frames of the same plan, no training part. Without ``train_scenes`` and
    ``test_split``, a condition whose scenes all lie in the devkit's official training split (v1.0-mini's night
    scenes are all in ``mini_train``) is built test-only, every key frame of its scenes a test frame
    (:attr:`BuildPlan.test_only_reason` says so)."""
    if only not in ONLY:
        raise NightbenchError(f"--only takes {' or '.join(o for o in ONLY if o)}, got {only!r}")
    if preset == MD4ALL:
        check_md4all_selection(train_scenes, test_split, lidar_sweeps)
        return plan_md4all(nusc)
    if preset not in PRESETS:
        raise NightbenchError(f"unknown preset '{preset}' (choose {', '.join(ALL_PRESETS)})")
    if lidar_sweeps < 1:
        raise NightbenchError(f"--lidar-sweeps must be >= 1, got {lidar_sweeps}")
    dataroot = Path(nusc.dataroot)
    condition = PRESETS[preset]
    train, test, reason = _split_scenes(nusc, condition, train_scenes, test_split is not None)
    training = only is None and not reason
    train_frames = {s["token"]: [planned_frame(nusc, dataroot, rec, s)
                                 for rec in nsr.sensor_chain(nusc, s, nsr.CAMERA)] for s in train} if training else {}
    lidar_chains: dict[str, list[dict]] = {}

    def lidar_chain(scene: dict) -> list[dict]:
        if scene["token"] not in lidar_chains:
            lidar_chains[scene["token"]] = nsr.sensor_chain(nusc, scene, nsr.LIDAR)
        return lidar_chains[scene["token"]]

    if test_split is not None:
        train_tokens = {s["token"] for s in train}
        source = str(test_split)
        test_frames = []
        for cam in resolve_test_split(nusc, test_split):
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
                     train_frames=train_frames, test_frames=test_frames, test_source=source, training=training,
                     test_only_reason=reason)


def _split_scenes(nusc, condition: str, train_scenes: str | Path | None, test_split: bool
                  ) -> tuple[list[dict], list[dict], str]:
    """The condition's training scenes and test pool (each sorted by name), and the reason when the build is
    test-only by default: no ``train_scenes`` and no test split given, and the devkit's official training split
    holds every scene of the condition (then every one of them is a test scene and none trains)."""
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
    if train_scenes is None and not test_split and selected and not test:
        split = "mini_train" if "mini" in nusc.version else "train"
        return [], selected, (f"the devkit's {split} split holds all {len(selected)} {condition} scene(s) of "
                              f"{nusc.version}, so no {condition} scene is left to test on: this build is test-only, "
                              f"every {condition} key frame is a test frame (--train-scenes FILE gives a train/test "
                              "split)")
    return train, test, ""


def check_md4all_selection(train_scenes: str | Path | None, test_split: str | Path | None, lidar_sweeps: int) -> None:
    """ns-md4all fixes its frames and GT sweep: ``--train-scenes``, ``--test-split`` and ``--lidar-sweeps`` > 1 are
    one-line errors."""
    for given, option in ((train_scenes, "--train-scenes"), (test_split, "--test-split")):
        if given is not None:
            raise NightbenchError(f"{option} does not apply to {MD4ALL}: md4all's test set is every CAM_FRONT key "
                                  "frame of the devkit's val scenes, with no training part", given)
    if lidar_sweeps != 1:
        raise NightbenchError(f"--lidar-sweeps does not apply to {MD4ALL}: md4all's GT is the key frame's own "
                              f"LIDAR_TOP sweep (got {lidar_sweeps})")


def md4all_scene_split(version: str) -> str:
    """The devkit split md4all's benchmark takes its scenes from: ``mini_val`` on a mini version, else ``val``."""
    return "mini_val" if "mini" in version else "val"


def md4all_scenes(nusc) -> list[dict]:
    """The scene records of the devkit's ``val`` (``mini_val``) split, in scene-table order."""
    from nuscenes.utils.splits import create_splits_scenes

    names = set(create_splits_scenes()[md4all_scene_split(nusc.version)])
    return [s for s in nusc.scene if s["name"] in names]


def md4all_frame(nusc, dataroot: Path, sample: dict, scene: dict, condition: str) -> PlannedFrame:
    """One ns-md4all test frame: the sample's CAM_FRONT key frame, its GT from the sample's own LIDAR_TOP sweep
    (md4all data/nuscenes_dataset.py:178-182) with the devkit's transform steps."""
    data = sample.get("data", {})
    table = Path(dataroot) / nusc.version / "sample_data.json"
    missing = [ch for ch in (nsr.CAMERA, nsr.LIDAR) if ch not in data]
    if missing:
        raise NightbenchError(f"sample {sample['token']} (scene {scene['name']}) has no {' and no '.join(missing)} "
                              "key frame", table)
    cam, lidar = nusc.get("sample_data", data[nsr.CAMERA]), nusc.get("sample_data", data[nsr.LIDAR])
    if (cam["width"], cam["height"]) != MD4ALL_SIZE:
        raise NightbenchError(f"CAM_FRONT sample_data {cam['token']} is {cam['width']}x{cam['height']}; md4all's GT "
                              "maps are 1600x900 (its ORIGINAL_SIZE)", table)
    sweep = SweepRef(path=nsr.sample_data_path(dataroot, lidar), token=lidar["token"],
                     timestamp=int(lidar["timestamp"]), T_cam_lidar=nsr.T_cam_lidar(nusc, cam, lidar),
                     devkit_chain=nsr.devkit_point_chain(nusc, cam, lidar))
    return planned_frame(nusc, dataroot, cam, scene, (sweep,), condition)


def plan_md4all(nusc) -> BuildPlan:
    """md4all's nuScenes val benchmark: every sample of the devkit's val scenes (``mini_val`` on v1.0-mini), in
    the order of the sample table (md4all data/nuscenes_dataset.py:327-337), as a CAM_FRONT test frame labelled with
    md4all's condition of its scene; no training scenes."""
    dataroot = Path(nusc.dataroot)
    scenes = md4all_scenes(nusc)
    by_token = {s["token"]: s for s in scenes}
    labels = {s["token"]: nsr.md4all_condition(s["description"]) for s in scenes}
    frames = [md4all_frame(nusc, dataroot, sample, by_token[sample["scene_token"]], labels[sample["scene_token"]])
              for sample in nusc.sample if sample["scene_token"] in by_token]
    split = md4all_scene_split(nusc.version)
    return BuildPlan(preset=MD4ALL, condition="all", train_scenes=[], test_scenes=scenes, train_frames={},
                     test_frames=frames, test_source=f"CAM_FRONT key frames of the devkit's {split} scenes, "
                     "sample-table order", scene_split=split, training=False)


def md4all_counts(nusc) -> dict:
    """``--counts`` of ns-md4all: scenes and frames per condition label, and the selected scenes whose description
    matched "rain" only inside another word (e.g. "drain"), from the tables alone."""
    plan = plan_md4all(nusc)
    scenes = {label: 0 for label in nsr.MD4ALL_LABELS}
    inside = []
    for s in plan.test_scenes:
        label = nsr.md4all_condition(s["description"])
        scenes[label] += 1
        words = nsr.rain_only_inside_words(s["description"])
        if words:
            inside.append({"scene": s["name"], "description": s["description"], "words": words, "condition": label})
    frames = condition_counts(f.condition for f in plan.test_frames)
    return {"version": nusc.version, "preset": MD4ALL, "scene_split": plan.scene_split,
            "conditions": {label: {"scenes": scenes[label], "frames": frames[label]} for label in nsr.MD4ALL_LABELS},
            "rain_only_inside_another_word": inside, "plan": plan.summary()}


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
                   test_split: str | Path | None = None, lidar_sweeps: int = 1, only: str | None = None) -> dict:
    """``nightbench build nuscenes --counts``: the scenes/frames per condition and the plan of a build, from the
    tables alone (no image or LiDAR file is opened); for ns-md4all :func:`md4all_counts`."""
    if preset == MD4ALL:
        check_md4all_selection(train_scenes, test_split, lidar_sweeps)
        return md4all_counts(nsr.open_nuscenes(dataroot, version))
    nusc = nsr.open_nuscenes(dataroot, version)
    return {"version": version, "conditions": table_counts(nusc),
            "plan": plan_build(nusc, preset, train_scenes, test_split, lidar_sweeps, only).summary()}
