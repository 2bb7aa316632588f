"""Write the synthetic world as a nuScenes dataroot that ``nuscenes.nuscenes.NuScenes(version, dataroot)`` loads.

DATAROOT/<version>/*.json          the 13 tables (category ... map), every row with a token
DATAROOT/samples/CAM_FRONT/<logfile>__CAM_FRONT__<t>.jpg    key frames (2 Hz), 1600x900, undistorted
DATAROOT/sweeps/CAM_FRONT/...jpg                            the other camera frames (12 Hz in all)
DATAROOT/samples/LIDAR_TOP/<logfile>__LIDAR_TOP__<t>.pcd.bin  key sweeps; sweeps/LIDAR_TOP/... (20 Hz in all)
DATAROOT/maps/<token>.png         the map mask (drivable area)
DATAROOT/synth_world/<scene-name>.json  analytic truth of each scene; synth_world/provenance.json last (the record
                                  of the one output-folder policy, nightbench.io.outdir)

Each scene is its own stretch of street (own world seed) placed at its own offset in the global frame. The
camera fires 15 ms after the LiDAR key sweep, and every sample_data row has its own ego pose at its own
timestamp, so the devkit's ego-motion compensation matters. Sweeps are instantaneous (no rolling shutter).
"""

from __future__ import annotations

import calendar
import hashlib
import json
import sys
import time
from collections.abc import Mapping, Sequence
from datetime import datetime, timedelta
from pathlib import Path
from typing import Any, NamedTuple

import cv2
import numpy as np
from tqdm import tqdm

from nightbench.errors import NightbenchError
from nightbench.geometry.transforms import euler_to_matrix, matrix_to_quat
from nightbench.io import atomic
from nightbench.io.hashing import build_manifest, manifest_hash
from nightbench.io.outdir import Flags, OutputDir, OutputSpec
from nightbench.provenance import provenance
from nightbench.synth.render import (
    FrameRenderer,
    check_render_scale,
    encode_image,
    keep_freed_memory,
    write_data_file,
)
from nightbench.synth.trajectory import Trajectory, random_profile
from nightbench.synth.truth import METADATA_FORMAT, NUSCENES_METADATA_DIR, WorldRecord
from nightbench.synth.world import MovingCar, Path2D, car_parts, generate_world

WIDTH, HEIGHT = 1600, 900
CAM_K = [[1255.2, 0.0, 801.6], [0.0, 1255.2, 452.9], [0.0, 0.0, 1.0]]  # invented
CAM_TRANSLATION = [1.69, 0.012, 1.51]  # in the ego frame (x forward, y left, z up), metres
CAM_RPY_ERROR = (0.0042, -0.0061, 0.0035)  # small mounting error on top of the nominal forward camera
LIDAR_TRANSLATION = [0.962, 0.004, 1.85]
LIDAR_YAW = -np.pi / 2 + 0.0047  # x axis to the right, as on the real car
LIDAR_PARAMS = {"type": "spinning", "rings": 32, "elevation_deg": [-30.0, 10.0], "azimuth_bins": 1085,
                "max_range": 80.0, "min_range": 1.0}
CAMERA_OFFSET_US = 15000  # camera key frame after the LiDAR key sweep
SAMPLE_PERIOD_US = 500000  # 2 Hz key frames
LIDAR_PER_SAMPLE = 10  # 20 Hz
CAMERA_PER_SAMPLE = 6  # 12 Hz
LEAD_S = 2.0

LOGS = {
    "day": ("n015-2018-07-24-11-22-45+0800", "singapore-onenorth"),
    "night": ("n015-2018-11-21-19-38-26+0800", "singapore-onenorth"),
    "rain": ("n008-2018-09-18-14-54-39-0400", "boston-seaport"),
}
DESCRIPTIONS = {
    "day": ["Day, parked cars, ped crossing", "Day, big street, buildings, turn ahead", "Day, narrow street, poles"],
    "night": ["Night, big street, bus stop", "Night, parked cars, street lamps", "Night, buildings, wall ahead"],
    "rain": ["Rain, wet road, parked cars", "Rain, big street, buildings"],
}


def _token(seed: int, *parts: Any) -> str:
    return hashlib.sha256(":".join(map(str, (seed,) + parts)).encode()).hexdigest()[:32]


def logfile_start_us(logfile: str) -> int:
    """UNIX microseconds of a nuScenes logfile name ``nXXX-YYYY-MM-DD-HH-MM-SS+ZZZZ`` (local time + offset)."""
    stamp, tz = logfile[5:24], logfile[24:]
    dt = datetime.strptime(stamp, "%Y-%m-%d-%H-%M-%S")
    sign = 1 if tz[0] == "+" else -1
    offset = timedelta(hours=int(tz[1:3]), minutes=int(tz[3:5])) * sign
    return calendar.timegm((dt - offset).timetuple()) * 1_000_000


def T_ego_camera() -> np.ndarray:
    """Camera optical frame (x right, y down, z forward) in the ego frame (x forward, y left, z up)."""
    nominal = np.array([[0, 0, 1], [-1, 0, 0], [0, -1, 0]], dtype=np.float64)
    T = np.eye(4)
    T[:3, :3] = nominal @ euler_to_matrix(*CAM_RPY_ERROR)
    T[:3, 3] = CAM_TRANSLATION
    return T


def T_ego_lidar() -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = euler_to_matrix(0.0021, -0.0013, LIDAR_YAW)
    T[:3, 3] = LIDAR_TRANSLATION
    return T


def _quat(R: np.ndarray) -> list[float]:
    return [float(v) for v in matrix_to_quat(R)]


def scene_plan(day_scenes: int, night_scenes: int, rain_scenes: int) -> list[tuple[str, int]]:
    """(condition, index within the condition) of every scene, in writing order."""
    return ([("day", i) for i in range(day_scenes)] + [("night", i) for i in range(night_scenes)]
            + [("rain", i) for i in range(rain_scenes)])


class SceneSpec(NamedTuple):
    """One synthetic scene: its name (scene table and truth key), its rendering condition (``day`` | ``night`` |
    ``rain``: light, weather and log) and its scene-table description (free text, what builders classify)."""

    name: str
    condition: str
    description: str


def default_scenes(day_scenes: int, night_scenes: int, rain_scenes: int) -> list[SceneSpec]:
    """The default scenes: scene-0001.. in the order day, night, rain, descriptions from ``DESCRIPTIONS``."""
    return [SceneSpec(f"scene-{number:04d}", cond, DESCRIPTIONS[cond][index % len(DESCRIPTIONS[cond])])
            for number, (cond, index) in enumerate(scene_plan(day_scenes, night_scenes, rain_scenes), start=1)]


def check_scenes(scenes: Sequence[Sequence[str]]) -> list[SceneSpec]:
    """Validate chosen scenes ``[(name, condition, description), ...]``: at least one, unique names usable as file
    names, a known condition, a string description."""
    specs = []
    for item in scenes:
        if len(item) != 3 or not all(isinstance(x, str) for x in item):
            raise NightbenchError(f"a scene is (name, condition, description) strings, got {item!r}")
        spec = SceneSpec(*item)
        if not spec.name or spec.name != spec.name.strip() or any(c in spec.name for c in "/\\") \
                or spec.name.startswith("."):
            raise NightbenchError(f"scene name {spec.name!r} is not usable as a file name")
        if spec.condition not in LOGS:
            raise NightbenchError(f"scene {spec.name}: condition {spec.condition!r} is not one of "
                                  f"{', '.join(LOGS)}")
        specs.append(spec)
    if not specs:
        raise NightbenchError("need at least one scene")
    names = [s.name for s in specs]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise NightbenchError(f"scene name(s) given twice: {', '.join(dup)}")
    return specs


def nuscenes_record(condition: str, index: int, number: int, seed: int, seconds: float, start_us: int,
                    moving_car: bool, name: str | None = None) -> WorldRecord:
    """World record of one synthetic nuScenes scene (``number`` = running scene number, 1-based, which seeds its
    world; ``name`` = its scene name and truth key, default ``scene-<number>``)."""
    rng = np.random.default_rng([int(seed), 40, number])
    duration = seconds + 2 * LEAD_S
    t0 = start_us - int(LEAD_S * 1e6)
    profile = random_profile(rng, float(rng.uniform(5.5, 8.5)), [])
    probe = Trajectory(Path2D((0, 0, 0), [(1.0, 0.0)]), profile, t0, duration, 1.75, [0.0] * 5)
    s_start = float(rng.uniform(5.0, 40.0))
    length = float(probe.arclength(np.array([duration + 1.0]))[0]) + s_start
    car = None
    if moving_car:
        s_at_start = s_start + float(probe.arclength(np.array([LEAD_S]))[0])
        car = MovingCar(s_ref=s_at_start + 35.0, t_ref_us=start_us, speed=-8.0, lateral=-1.75,
                        parts=car_parts(np.random.default_rng([int(seed), 41, number]), headlights=True))
    world_seed = int(seed) * 7919 + 101 + number
    world = generate_world(world_seed, length + 60.0, moving_car=car)
    traj = Trajectory(world.path, profile, t0, duration, world.lane_offset,
                      [float(x) for x in rng.uniform(0, 2 * np.pi, 5)], s_start=s_start)
    psi = float(rng.uniform(-np.pi, np.pi))
    T_global_S = np.eye(4)
    T_global_S[:3, :3] = euler_to_matrix(0.0, 0.0, psi)
    T_global_S[:3, 3] = [300.0 + 650.0 * number, 850.0 + 420.0 * (number % 3), 0.0]
    meta = {
        "format": METADATA_FORMAT, "format_version": 1, "kind": "nuscenes",
        "key": name or f"scene-{number:04d}",
        "condition": condition,
        "world": world.to_dict(), "trajectory": traj.to_dict(), "T_world_S": T_global_S.tolist(),
        "world_frame": "nuScenes global (map) frame, z up",
        "vehicle": {"T_base_vehicle": np.eye(4).tolist(), "frame": "ego: x forward, y left, z up, on the ground"},
        "camera": {"K": CAM_K, "width": WIDTH, "height": HEIGHT, "T_vehicle_camera": T_ego_camera().tolist(),
                   "distortion": None, "channel": "CAM_FRONT"},
        "lidar": {**LIDAR_PARAMS, "T_vehicle_lidar": T_ego_lidar().tolist(), "channel": "LIDAR_TOP"},
        "seed": int(seed),
    }
    return WorldRecord(meta)


def lidar_file_points(record: WorldRecord, t_us: int) -> np.ndarray:
    """The .pcd.bin content of one sweep: float32 (N, 5) x, y, z (sensor frame), intensity, ring index."""
    pts, valid, prim = record.lidar_cast(t_us)
    rings = int(record.lidar_params["rings"])
    ring = np.repeat(np.arange(rings), len(pts) // rings)
    boxes = record.world.boxes_at(t_us)
    albedo = np.full(len(prim), 0.21)
    onbox = prim > 0
    albedo[onbox] = boxes.color[prim[onbox] - 1].mean(axis=1)
    intensity = np.clip(4.0 + 90.0 * albedo, 0, 255)
    out = np.concatenate([pts, intensity[:, None], ring[:, None]], axis=1)[valid]
    return out.astype(np.float32)


def _map_png(path: Path) -> None:
    """The map mask the devkit requires (uint8, 255 = foreground): a placeholder disc, not the synthetic roads."""
    img = np.zeros((400, 400), np.uint8)
    cv2.circle(img, (200, 200), 150, 255, -1)
    atomic.write_bytes(path, encode_image(".png", img))


def _owned(params: Mapping[str, Any]) -> list[str]:
    """The files a run with ``params`` writes into the dataroot (its version folder holds the 13 tables)."""
    return ["samples/*", "sweeps/*", "maps/*.png", f"{NUSCENES_METADATA_DIR}/*.json", f"{params.get('version')}/*.json"]


# The dataroot under the one output-folder policy (nightbench.io.outdir): synth_world/provenance.json is the record,
# written last; the analytic truth (synth_world/<scene>.json) comes first, so that folder alone marks a dataroot an
# earlier nightbench began without a state file.
DATAROOT_OUTPUT = OutputSpec(what="synthetic nuScenes dataroot", record=f"{NUSCENES_METADATA_DIR}/provenance.json",
                             owned=_owned, marks=(NUSCENES_METADATA_DIR,))


def _static_tables(seed: int, conditions: set[str]) -> dict[str, list[dict]]:
    """The 13 tables with their scene-independent rows: categories, attributes, visibility, sensors, the logs of
    the ``conditions`` used and the map."""
    T: dict[str, list[dict]] = {name: [] for name in [
        "category", "attribute", "visibility", "instance", "sensor", "calibrated_sensor", "ego_pose", "log", "scene",
        "sample", "sample_data", "sample_annotation", "map"]}
    for name, desc in [("vehicle.car", "Vehicle designed primarily for personal use."),
                       ("movable_object.barrier", "Temporary road barrier."),
                       ("static_object.bicycle_rack", "Area or device intended to park or secure bicycles.")]:
        T["category"].append({"token": _token(seed, "category", name), "name": name, "description": desc})
    for name in ["vehicle.moving", "vehicle.parked", "vehicle.stopped"]:
        T["attribute"].append({"token": _token(seed, "attribute", name), "name": name,
                               "description": name.split(".")[1].capitalize() + " vehicle."})
    for i, level in enumerate(["v0-40", "v40-60", "v60-80", "v80-100"], start=1):
        T["visibility"].append({"token": str(i), "level": level,
                                "description": f"visibility of the object is {level[1:]} %"})
    T["sensor"] = [{"token": _token(seed, "sensor", ch), "channel": ch, "modality": mod}
                   for ch, mod in (("CAM_FRONT", "camera"), ("LIDAR_TOP", "lidar"))]
    for cond in ("day", "night", "rain"):
        if cond in conditions:
            logfile, location = LOGS[cond]
            T["log"].append({"token": _token(seed, "log", logfile), "logfile": logfile,
                             "vehicle": logfile.split("-")[0], "date_captured": logfile[5:15], "location": location})
    map_token = _token(seed, "map", "mask")
    T["map"].append({"token": map_token, "log_tokens": [r["token"] for r in T["log"]], "category": "semantic_prior",
                     "filename": f"maps/{map_token}.png"})
    return T


def _scene_rows(T: dict[str, list[dict]], rec: WorldRecord, spec: SceneSpec, number: int, seed: int,
                n_samples: int, start_us: int) -> list[tuple]:
    """Append one scene's rows (calibration, samples, scene, ego poses, sample_data) to the tables ``T``; return
    its data-file jobs ``(record, condition, sample_data row, channel, index in the channel)``."""
    name, cond, logfile = rec.key, spec.condition, LOGS[spec.condition][0]
    scene_tok = _token(seed, "scene", name)
    rng = np.random.default_rng([int(seed), 42, number])
    sensor_tok = {ch: _token(seed, "sensor", ch) for ch in ("CAM_FRONT", "LIDAR_TOP")}
    cs_cam = _token(seed, "calibrated_sensor", name, "CAM_FRONT")
    cs_lid = _token(seed, "calibrated_sensor", name, "LIDAR_TOP")
    Tc, Tl = T_ego_camera(), T_ego_lidar()
    T["calibrated_sensor"] += [
        {"token": cs_cam, "sensor_token": sensor_tok["CAM_FRONT"], "translation": Tc[:3, 3].tolist(),
         "rotation": _quat(Tc[:3, :3]), "camera_intrinsic": CAM_K},
        {"token": cs_lid, "sensor_token": sensor_tok["LIDAR_TOP"], "translation": Tl[:3, 3].tolist(),
         "rotation": _quat(Tl[:3, :3]), "camera_intrinsic": []},
    ]
    n_lidar = (n_samples - 1) * LIDAR_PER_SAMPLE + 1
    n_cam = (n_samples - 1) * CAMERA_PER_SAMPLE + 1
    t_lidar = start_us + 50000 * np.arange(n_lidar, dtype=np.int64) + rng.integers(-300, 301, n_lidar)
    t_cam = (start_us + CAMERA_OFFSET_US + np.rint(np.arange(n_cam) * SAMPLE_PERIOD_US / CAMERA_PER_SAMPLE)
             .astype(np.int64) + rng.integers(-400, 401, n_cam))
    sample_tok = [_token(seed, "sample", name, k) for k in range(n_samples)]
    for k in range(n_samples):
        T["sample"].append({"token": sample_tok[k], "timestamp": int(t_lidar[k * LIDAR_PER_SAMPLE]),
                            "prev": sample_tok[k - 1] if k else "",
                            "next": sample_tok[k + 1] if k + 1 < n_samples else "", "scene_token": scene_tok})
    T["scene"].append({"token": scene_tok, "log_token": _token(seed, "log", logfile), "nbr_samples": n_samples,
                       "first_sample_token": sample_tok[0], "last_sample_token": sample_tok[-1], "name": name,
                       "description": spec.description})
    jobs = []
    for channel, ts, per, cs in (("LIDAR_TOP", t_lidar, LIDAR_PER_SAMPLE, cs_lid),
                                 ("CAM_FRONT", t_cam, CAMERA_PER_SAMPLE, cs_cam)):
        toks = [_token(seed, "sample_data", name, channel, i) for i in range(len(ts))]
        poses = rec.T_world_vehicle(ts)
        for i, t in enumerate(ts.tolist()):
            key = i % per == 0
            ep = _token(seed, "ego_pose", name, channel, i)
            T["ego_pose"].append({"token": ep, "timestamp": t, "translation": poses[i, :3, 3].tolist(),
                                  "rotation": _quat(poses[i, :3, :3])})
            ext = "jpg" if channel == "CAM_FRONT" else "pcd.bin"
            folder = "samples" if key else "sweeps"
            row = {"token": toks[i], "sample_token": sample_tok[-(-i // per)], "ego_pose_token": ep,
                   "calibrated_sensor_token": cs, "timestamp": t,
                   "fileformat": "jpg" if channel == "CAM_FRONT" else "pcd", "is_key_frame": key,
                   "height": HEIGHT if channel == "CAM_FRONT" else 0,
                   "width": WIDTH if channel == "CAM_FRONT" else 0,
                   "filename": f"{folder}/{channel}/{logfile}__{channel}__{t}.{ext}",
                   "prev": toks[i - 1] if i else "", "next": toks[i + 1] if i + 1 < len(ts) else ""}
            T["sample_data"].append(row)
            jobs.append((rec, cond, row, channel, i))
    return jobs


def _write_data_files(root: Path, jobs: list[tuple], seed: int, render_scale: float, resume: bool,
                      progress: bool) -> None:
    """Cast every LiDAR sweep and render every CAM_FRONT image of ``jobs`` (skipping files already there when
    ``resume``)."""
    renderers = {}
    for rec, cond, row, channel, i in tqdm(jobs, desc="synth nuscenes", unit="file", file=sys.stderr,
                                           disable=not progress):
        path = root / row["filename"]
        if resume and path.is_file():
            continue
        if channel == "LIDAR_TOP":
            write_data_file(path, lidar_file_points(rec, row["timestamp"]).tobytes())
        else:
            if rec.key not in renderers:
                renderers[rec.key] = FrameRenderer(rec, cond, seed, render_scale)
            rgb = renderers[rec.key].rgb(row["timestamp"], i)
            write_data_file(path, encode_image(".jpg", rgb[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, 92]))


def _write_truth_and_tables(root: Path, version: str, T: dict[str, list[dict]], records: list[WorldRecord],
                            params: dict, seed: int) -> None:
    """Each scene's analytic truth (synth_world/<scene>.json), the 13 tables and the map mask."""
    for rec in records:
        meta = dict(rec.meta)
        meta["provenance"] = provenance("nightbench synth nuscenes", params)
        meta["scene_token"] = _token(seed, "scene", rec.key)
        atomic.write_json(root / NUSCENES_METADATA_DIR / f"{rec.key}.json", meta)
    for name, rows in T.items():
        atomic.write_text(root / version / f"{name}.json", json.dumps(rows, indent=0, sort_keys=True) + "\n")
    _map_png(root / T["map"][0]["filename"])


def _provenance(root: Path, version: str, T: dict[str, list[dict]], records: list[WorldRecord],
                params: dict) -> dict[str, Any]:
    """synth_world/provenance.json, the record written last: the parameters, the scenes and the SHA-256 manifest of
    every file."""
    meta_dir = root / NUSCENES_METADATA_DIR
    files = [root / r["filename"] for r in T["sample_data"]] + [root / version / f"{n}.json" for n in T]
    files += [root / T["map"][0]["filename"]] + [meta_dir / f"{r.key}.json" for r in records]
    manifest = build_manifest(root, [f.relative_to(root) for f in files])
    return {"format": "nightbench-synth-provenance", "provenance": provenance("nightbench synth nuscenes", params),
            "version": version, "scenes": {r.key: r.meta["condition"] for r in records}, "manifest": manifest,
            "manifest_hash": manifest_hash(manifest)}


def _scene_specs(day_scenes: int, night_scenes: int, rain_scenes: int, scenes: Sequence[Sequence[str]] | None
                 ) -> list[SceneSpec]:
    """The scenes to write: the chosen ones (checked), else the numbered day, night and rain scenes."""
    if scenes is not None:
        return check_scenes(scenes)
    if min(day_scenes, night_scenes, rain_scenes) < 0 or day_scenes + night_scenes + rain_scenes == 0:
        raise NightbenchError("need at least one scene and no negative scene counts")
    return default_scenes(day_scenes, night_scenes, rain_scenes)


def _parameters(version: str, specs: list[SceneSpec], seconds_per_scene: float, seed: int, moving_car: bool,
                render_scale: float, chosen: bool) -> dict[str, Any]:
    """The parameters recorded in every truth file and the record (and compared by ``resume``)."""
    counts = {f"{c}_scenes": sum(s.condition == c for s in specs) for c in ("day", "night", "rain")}
    params: dict[str, Any] = {"version": version, **counts, "seconds_per_scene": float(seconds_per_scene),
                              "seed": int(seed), "moving_car": bool(moving_car)}
    if chosen:
        params["scenes"] = [list(s) for s in specs]
    if render_scale != 1:
        params["render_scale"] = float(render_scale)
    return params


def _plan_scenes(specs: list[SceneSpec], seed: int, seconds_per_scene: float, moving_car: bool
                 ) -> tuple[dict[str, list[dict]], list[WorldRecord], list[tuple]]:
    """The tables, the world record of every scene and the data-file jobs, in scene-table order."""
    n_samples = int(np.floor(seconds_per_scene / 0.5 + 1e-9)) + 1
    T = _static_tables(seed, {s.condition for s in specs})
    records, jobs, seen = [], [], {"day": 0, "night": 0, "rain": 0}
    for number, spec in enumerate(specs, start=1):
        index, seen[spec.condition] = seen[spec.condition], seen[spec.condition] + 1  # within the condition
        start_us = logfile_start_us(LOGS[spec.condition][0]) + int((60 + index * (seconds_per_scene + 30.0)) * 1e6)
        rec = nuscenes_record(spec.condition, index, number, seed, seconds_per_scene, start_us, moving_car, spec.name)
        records.append(rec)
        jobs += _scene_rows(T, rec, spec, number, seed, n_samples, start_us)
    return T, records, jobs


def write_nuscenes_logs(out_dir: str | Path, version: str = "v1.0-mini", day_scenes: int = 2, night_scenes: int = 2,
                        rain_scenes: int = 1, seconds_per_scene: float = 4.0, seed: int = 0, *,
                        scenes: Sequence[Sequence[str]] | None = None, moving_car: bool = False,
                        render_scale: float = 1.0, resume: bool = False, force: bool = False,
                        progress: bool = True) -> Path:
    """Render synthetic scenes into a nuScenes dataroot ``out_dir`` and return it.

    Scenes are numbered scene-0001.. in the order day, night, rain, unless ``scenes`` chooses them:
    ``[(name, condition, description), ...]`` in scene-table order (condition ``day`` | ``night`` | ``rain`` sets
    the light, weather and log; the description is written as given, e.g. to name scenes as the devkit's
    ``mini_val`` split does), which replaces the three counts. ``seconds_per_scene`` (>= 0.5) is the
    time from the first to the last key frame. The dataroot follows the one output-folder policy
    (docs/architecture.md): a finished one (synth_world/provenance.json present) is refused unless ``force``
    (rewrite) or ``resume`` with the same parameters (kept as is; an unfinished one is continued); a folder holding
    files nightbench did not write (e.g. a real nuScenes version) is never touched. ``render_scale``: see
    :class:`~nightbench.synth.render.FrameRenderer` (recorded in the parameters when not 1).
    """
    root = Path(out_dir)
    render_scale = check_render_scale(render_scale)
    if seconds_per_scene < 0.5:
        raise NightbenchError(f"seconds per scene must be at least 0.5 (got {seconds_per_scene})")
    specs = _scene_specs(day_scenes, night_scenes, rain_scenes, scenes)
    params = _parameters(version, specs, seconds_per_scene, seed, moving_car, render_scale, scenes is not None)
    with OutputDir(root, DATAROOT_OUTPUT, params, Flags(resume=resume, force=force)) as out:
        if out.report_kept(progress):
            return root
        keep_freed_memory()
        started = time.perf_counter()
        T, records, jobs = _plan_scenes(specs, seed, seconds_per_scene, moving_car)
        # truth first (usable while images are still being written), tables, then the data files, the record last
        _write_truth_and_tables(root, version, T, records, params, seed)
        _write_data_files(root, jobs, seed, render_scale, out.continuing, progress)
        out.write_record(_provenance(root, version, T, records, params))
    if progress:
        counts = ", ".join(f"{params[f'{c}_scenes']} {c}" for c in ("day", "night", "rain"))
        print(f"synth nuscenes: {len(records)} scenes ({counts}), {len(jobs)} files in "
              f"{time.perf_counter() - started:.1f} s -> {root}", file=sys.stderr)
    return root
