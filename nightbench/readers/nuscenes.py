"""Read nuScenes through the official devkit: scenes, camera/LiDAR chains, calibration, poses, point files.

Everything about the dataset's tables goes through :class:`nuscenes.nuscenes.NuScenes` (no JSON parsing of our
own); this module only turns the devkit's records into float64 4x4 transforms (``T_<to>_<from>``), sorted frame
lists and clear :class:`~nightbench.errors.NightbenchError` messages instead of the devkit's asserts.
"""

from __future__ import annotations

import contextlib
import io
import os
import re
from pathlib import Path

import numpy as np

from nightbench.errors import NightbenchError
from nightbench.geometry.transforms import se3_from_quat

CAMERA = "CAM_FRONT"
LIDAR = "LIDAR_TOP"
LIDAR_POINT_BYTES = 20  # (x, y, z, intensity, ring) as float32
TABLES = ("category", "attribute", "visibility", "instance", "sensor", "calibrated_sensor", "ego_pose", "log",
          "scene", "sample", "sample_data", "sample_annotation", "map")


def open_nuscenes(dataroot: str | Path, version: str):
    """Load the devkit's ``NuScenes(version, dataroot)`` quietly, with one-line errors for what it would assert.

    Checks first that ``dataroot/version`` exists and holds every table file the devkit opens, and that the map
    masks it loads are present.
    """
    from nuscenes.nuscenes import NuScenes

    root = Path(dataroot)
    if not root.is_dir():
        raise NightbenchError("nuScenes dataroot does not exist", root)
    table_root = root / version
    if not table_root.is_dir():
        found = sorted(p.name for p in root.iterdir() if p.is_dir() and p.name.startswith("v1.0"))
        raise NightbenchError(f"version folder '{version}' not found (found: {', '.join(found) or 'none'})",
                              table_root)
    for table in TABLES:
        if not (table_root / f"{table}.json").is_file():
            raise NightbenchError(f"table '{table}.json' is missing", table_root)
    try:
        with contextlib.redirect_stdout(io.StringIO()):
            nusc = NuScenes(version=version, dataroot=str(root), verbose=False)
    except AssertionError as exc:  # e.g. a missing map mask PNG
        raise NightbenchError(f"the nuScenes devkit refused this dataset: {exc}", table_root) from None
    except (ValueError, KeyError, TypeError, AttributeError) as exc:  # malformed tables
        raise NightbenchError(f"the nuScenes devkit cannot load the tables ({type(exc).__name__}: {exc})",
                              table_root) from None
    check_records(nusc, table_root)
    return nusc


# Fields nightbench reads, per table (the devkit adds ``channel`` and ``sensor_modality`` to sample_data).
REQUIRED_FIELDS = {
    "scene": ("token", "name", "description", "first_sample_token"),
    "sample": ("token", "scene_token", "timestamp"),
    "sample_data": ("token", "sample_token", "ego_pose_token", "calibrated_sensor_token", "filename", "timestamp",
                    "is_key_frame", "width", "height", "prev", "next"),
    "calibrated_sensor": ("token", "sensor_token", "translation", "rotation", "camera_intrinsic"),
    "ego_pose": ("token", "translation", "rotation"),
    "sensor": ("token", "channel"),
}


def check_records(nusc, table_root: Path) -> None:
    """One-line errors for a table that is not a list of records, or a record that lacks a field nightbench
    reads (naming the table file and the record's token), instead of a KeyError deep in a build."""
    for table, fields in REQUIRED_FIELDS.items():
        records = getattr(nusc, table, None)
        path = table_root / f"{table}.json"
        if not isinstance(records, list) or not all(isinstance(r, dict) for r in records):
            raise NightbenchError("table is not a list of records (JSON objects)", path)
        if table in ("scene", "sample", "sample_data") and not records:
            raise NightbenchError("table has no records", path)
        need = set(fields)
        for rec in records:
            if not need <= rec.keys():
                missing = sorted(need - rec.keys())
                raise NightbenchError(f"record {rec.get('token', '(without a token)')} lacks field(s) "
                                      f"{', '.join(missing)}", path)


# --- scenes ------------------------------------------------------------------------------------------------
def scene_condition(description: str) -> str:
    """``night`` if the description mentions night (case-insensitive), else ``rain`` if it mentions rain, else
    ``day``. A rainy night counts as night; "day" means neither night nor rain."""
    text = description.lower()
    if "night" in text:
        return "night"
    if "rain" in text:
        return "rain"
    return "day"


MD4ALL_LABELS = ("day-clear", "day-rain", "night-clear", "night-rain")


def md4all_condition(description: str) -> str:
    """md4all's condition label of a scene description: ``night`` if the lower-cased text contains "night", else
    ``day``; then ``-rain`` if it contains "rain", else ``-clear`` (plain substring tests, as md4all's
    ``get_scenes_weather_info``, data/nuscenes_dataset.py:377-390: "drain" or "train" count as rain)."""
    text = description.lower()
    return ("night" if "night" in text else "day") + ("-rain" if "rain" in text else "-clear")


def rain_only_inside_words(description: str) -> list[str]:
    """The words holding "rain" in a description where "rain" is never a word of its own (e.g. ``["drain"]`` for
    "Day, drain cover"); [] when the description has the word "rain" or no "rain" at all. These are the scenes
    :func:`md4all_condition` labels rain by its substring test only."""
    words = re.findall(r"[a-z]+", description.lower())
    holding = [w for w in words if "rain" in w]
    return [] if "rain" in words else holding


def scenes_by_condition(nusc, condition: str) -> list[dict]:
    """Scene records whose :func:`scene_condition` is ``condition``, sorted by scene name (deterministic)."""
    return sorted((s for s in nusc.scene if scene_condition(s["description"]) == condition),
                  key=lambda s: s["name"])


def scene_samples(nusc, scene: dict) -> list[str]:
    """Sample tokens of a scene in time order, along the ``next`` chain from ``first_sample_token``."""
    tokens = []
    token = scene["first_sample_token"]
    while token:
        tokens.append(token)
        token = nusc.get("sample", token)["next"]
    return tokens


def sensor_chain(nusc, scene: dict, channel: str) -> list[dict]:
    """Every sample_data record of ``channel`` in a scene (key frames and sweeps), in time order.

    Starts at the channel's record of the scene's first key frame, walks ``prev`` back and ``next`` forward, and
    keeps the records whose sample belongs to the scene.
    """
    samples = scene_samples(nusc, scene)
    in_scene = set(samples)
    first = nusc.get("sample", samples[0])["data"].get(channel)
    if first is None:
        raise NightbenchError(f"scene {scene['name']} has no {channel} data")
    chain = [nusc.get("sample_data", first)]
    while chain[0]["prev"]:
        rec = nusc.get("sample_data", chain[0]["prev"])
        if rec["sample_token"] not in in_scene:
            break
        chain.insert(0, rec)
    while chain[-1]["next"]:
        rec = nusc.get("sample_data", chain[-1]["next"])
        if rec["sample_token"] not in in_scene:
            break
        chain.append(rec)
    return chain


def key_frames(nusc, scene: dict, channel: str = CAMERA) -> list[dict]:
    """The channel's key-frame sample_data records of a scene, in time order."""
    return [nusc.get("sample_data", nusc.get("sample", s)["data"][channel]) for s in scene_samples(nusc, scene)]


def basename_index(nusc, channel: str | None = None) -> dict[str, str]:
    """Map the basename without extension of every sample_data file (``samples/`` or ``sweeps/``) to its token."""
    return {Path(rec["filename"]).name.split(".")[0]: rec["token"] for rec in nusc.sample_data
            if channel is None or rec["channel"] == channel}


def frame_id(sample_data: dict) -> str:
    """nightbench's id of a camera frame: its file basename without extension (as RNW's split files)."""
    return Path(sample_data["filename"]).name.split(".")[0]


def scene_of(nusc, sample_data: dict) -> dict:
    """The scene record a sample_data belongs to."""
    return nusc.get("scene", nusc.get("sample", sample_data["sample_token"])["scene_token"])


# --- calibration and poses ----------------------------------------------------------------------------------
def T_ego_sensor(nusc, sample_data: dict) -> np.ndarray:
    """4x4 float64 sensor -> ego transform of a sample_data (its calibrated_sensor record)."""
    cs = nusc.get("calibrated_sensor", sample_data["calibrated_sensor_token"])
    return se3_from_quat(cs["translation"], cs["rotation"])


def T_global_ego(nusc, sample_data: dict) -> np.ndarray:
    """4x4 float64 ego -> global transform at the sample_data's timestamp (its ego_pose record)."""
    pose = nusc.get("ego_pose", sample_data["ego_pose_token"])
    return se3_from_quat(pose["translation"], pose["rotation"])


def camera_intrinsic(nusc, sample_data: dict) -> np.ndarray:
    """3x3 float64 pinhole matrix of a camera sample_data (nuScenes images are already undistorted)."""
    cs = nusc.get("calibrated_sensor", sample_data["calibrated_sensor_token"])
    K = np.asarray(cs["camera_intrinsic"], dtype=np.float64)
    if K.shape != (3, 3):
        raise NightbenchError(f"calibrated_sensor {cs['token']} has no 3x3 camera_intrinsic")
    return K


def T_cam_lidar(nusc, cam: dict, lidar: dict) -> np.ndarray:
    """The devkit's ``map_pointcloud_to_image`` chain fused into one float64 4x4: LiDAR sensor -> ego at LiDAR
    time -> global -> ego at camera time -> camera.

    ``T_cam_lidar = inv(T_ego_cam) @ inv(T_global_ego[t_cam]) @ T_global_ego[t_lidar] @ T_ego_lidar``.
    """
    from nightbench.geometry.transforms import inv_se3

    return (inv_se3(T_ego_sensor(nusc, cam)) @ inv_se3(T_global_ego(nusc, cam))
            @ T_global_ego(nusc, lidar) @ T_ego_sensor(nusc, lidar))


def devkit_point_chain(nusc, cam: dict, lidar: dict) -> tuple[tuple[str, np.ndarray], ...]:
    """The devkit's ``map_pointcloud_to_image`` point-cloud steps for a LiDAR sample_data and a camera sample_data,
    in its order and with its own float64 matrices and vectors (pyquaternion's ``rotation_matrix``, the tables'
    translations): ``(kind, array)`` with kind ``rotate`` (``R @ p``), ``rotate_transposed`` (``R.T @ p``) or
    ``translate`` (``p + t``). nuscenes/nuscenes.py:886-903 of devkit 1.2.0: LiDAR -> ego at LiDAR time ->
    global -> ego at camera time -> camera. Applied by :func:`nightbench.builders.nuscenes.gt_md4all.apply_chain`.
    """
    from pyquaternion import Quaternion

    def record(table: str, field: str, rec: dict) -> dict:
        return nusc.get(table, rec[field])

    cs_lidar = record("calibrated_sensor", "calibrated_sensor_token", lidar)
    pose_lidar = record("ego_pose", "ego_pose_token", lidar)
    pose_cam = record("ego_pose", "ego_pose_token", cam)
    cs_cam = record("calibrated_sensor", "calibrated_sensor_token", cam)
    return (("rotate", Quaternion(cs_lidar["rotation"]).rotation_matrix),
            ("translate", np.array(cs_lidar["translation"])),
            ("rotate", Quaternion(pose_lidar["rotation"]).rotation_matrix),
            ("translate", np.array(pose_lidar["translation"])),
            ("translate", -np.array(pose_cam["translation"])),
            ("rotate_transposed", Quaternion(pose_cam["rotation"]).rotation_matrix),
            ("translate", -np.array(cs_cam["translation"])),
            ("rotate_transposed", Quaternion(cs_cam["rotation"]).rotation_matrix))


def sweeps_nearest(chain: list[dict], timestamp: int, count: int) -> list[dict]:
    """The ``count`` records of a time-ordered chain nearest in time to ``timestamp`` (the nearest first; ties go
    to the earlier record), e.g. the LIDAR_TOP sweeps around a camera frame."""
    if not chain:
        return []
    t = np.array([r["timestamp"] for r in chain], dtype=np.int64)
    order = np.lexsort((np.arange(len(t)), np.abs(t - int(timestamp))))
    return [chain[i] for i in order[:count]]


# --- files --------------------------------------------------------------------------------------------------
def sample_data_path(dataroot: str | Path, sample_data: dict) -> Path:
    """Absolute path of a sample_data file."""
    return Path(dataroot) / sample_data["filename"]


def read_lidar_points(path: str | Path) -> np.ndarray:
    """LIDAR_TOP points of a ``.pcd.bin`` file as float32 (N, 5): x, y, z (metres, sensor frame), intensity, ring.

    The same bytes the devkit's ``LidarPointCloud.from_file`` reads; one-line errors for a missing file or a size
    that is not a multiple of 20 bytes (a truncated download).
    """
    path = Path(path)
    try:
        size = os.path.getsize(path)
    except FileNotFoundError:
        raise NightbenchError("LiDAR file is missing", path) from None
    if size == 0:
        raise NightbenchError("LiDAR file is empty (0 bytes)", path)
    if size % LIDAR_POINT_BYTES:
        raise NightbenchError(f"LiDAR file is truncated: {size} bytes is not a multiple of {LIDAR_POINT_BYTES} "
                              "(5 float32 per point)", path)
    return np.fromfile(path, dtype=np.float32).reshape(-1, 5)
