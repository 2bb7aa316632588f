"""Write the synthetic world as raw Oxford RobotCar logs (the on-disk layout of the real download and SDK).

ROOT/<sequence>/stereo/left/<t>.png        1280x960 uint8, GBRG Bayer mosaic, lens-distorted
ROOT/<sequence>/stereo.timestamps          "<t> <chunk>" per frame, ~16 Hz
ROOT/<sequence>/lms_front/<t>.bin          float64 interleaved (x, y, reflectance), 541 returns, 50 Hz
ROOT/<sequence>/lms_front.timestamps
ROOT/<sequence>/gps/ins.csv                50 Hz INS (northing/easting/down, roll/pitch/yaw, velocities)
ROOT/<sequence>/vo/vo.csv                  one row per consecutive stereo pair
ROOT/<sequence>/synth_world.json           what the analytic truth needs (+ provenance and file hashes)
ROOT/extrinsics/{stereo,lms_front,ins}.txt, ROOT/models/stereo_wide_left.txt, ..._distortion_lut.bin

Calibration values are invented (plausible for a hatchback with a bumper LiDAR) and identical for every seed,
so day and night sequences written into one ROOT share them.
"""

from __future__ import annotations

import calendar
import io
import sys
import time
from collections.abc import Mapping
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from nightbench import facts
from nightbench.errors import NightbenchError
from nightbench.geometry.transforms import se3_from_xyzrpy, xyzrpy_from_se3
from nightbench.io import atomic
from nightbench.io.hashing import build_manifest, manifest_hash
from nightbench.io.outdir import Flags, OutputDir, OutputSpec
from nightbench.provenance import provenance
from nightbench.synth.raycast import distort_normalized
from nightbench.synth.render import (
    FrameRenderer,
    check_render_scale,
    encode_image,
    keep_freed_memory,
    write_data_file,
)
from nightbench.synth.trajectory import Trajectory, random_profile
from nightbench.synth.truth import METADATA_FORMAT, ROBOTCAR_METADATA, WorldRecord
from nightbench.synth.world import MovingCar, Path2D, car_parts, generate_world

DAY_SEQUENCE = facts.ROBOTCAR_DAY_SEQUENCE
NIGHT_SEQUENCE = facts.ROBOTCAR_NIGHT_SEQUENCE

WIDTH, HEIGHT = facts.ROBOTCAR_IMAGE_SIZE
FX = FY = 977.3
CX, CY = 638.4, 484.7
DISTORTION = (-0.118, 0.021)  # radial k1, k2 of the raw image (invented)
CAMERA_HEIGHT = 1.52  # left stereo lens above the ground, metres
# sensor poses in the vehicle frame (x y z roll pitch yaw), invented
LMS_FRONT_XYZRPY = (1.72, -0.03, 1.06, 0.004, -1.1345, 0.006)  # bumper, pitched down 65 degrees
INS_XYZRPY = (-1.24, 0.02, -0.28, 0.0031, -0.0042, 0.0057)
# G_camera_image: image axes (z forward, x right, y down) -> camera axes (x forward, y right, z down)
G_CAMERA_IMAGE = np.array([[0, 0, 1, 0], [1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 0, 1]], dtype=np.float64)
# FLU base on the ground -> FRD vehicle frame at lens height
T_BASE_VEHICLE = np.array([[1, 0, 0, 0], [0, -1, 0, 0], [0, 0, -1, CAMERA_HEIGHT], [0, 0, 0, 1]], dtype=np.float64)
LMS_PARAMS = {"type": "lms", "angles_deg": [-135.0, 135.0, 0.5], "max_range": 50.0, "min_range": 0.05}

STEREO_PERIOD_US = 62500  # 16 Hz
LMS_PERIOD_US = 20000  # 50 Hz
INS_PERIOD_US = 20000  # 50 Hz
LEAD_S = 6.5  # seconds of INS / LiDAR before the first and after the last image
CHUNK_S = 30.0  # seconds per download chunk
V_MEAN = 7.0  # m/s
UTM_ORIGIN = (5735240.0, 620180.0, -61.3)  # northing, easting, down of the scene origin (Oxford-like, zone 30U)
LAT_LON_ORIGIN = (51.75405, -1.25671)


def sequence_start_us(sequence: str) -> int:
    """UNIX microseconds of a RobotCar sequence name ``YYYY-MM-DD-HH-MM-SS`` (read as UTC)."""
    try:
        dt = datetime.strptime(sequence, "%Y-%m-%d-%H-%M-%S")
    except ValueError:
        raise NightbenchError(f"sequence name {sequence!r} is not like 2014-12-16-18-44-24") from None
    return calendar.timegm(dt.timetuple()) * 1_000_000


def T_world_S_robotcar(seed: int) -> np.ndarray:
    """Scene frame (x, y horizontal, z up) -> north/east/down world frame with UTM-like offsets."""
    rng = np.random.default_rng([int(seed), 5])
    psi = rng.uniform(-np.pi, np.pi)
    R_ned_enu = np.array([[0, 1, 0], [1, 0, 0], [0, 0, -1]], dtype=np.float64)
    Rz = np.array([[np.cos(psi), -np.sin(psi), 0], [np.sin(psi), np.cos(psi), 0], [0, 0, 1]])
    T = np.eye(4)
    T[:3, :3] = R_ned_enu @ Rz
    T[:3, 3] = UTM_ORIGIN
    return T


def robotcar_record(night: bool, frames: int, seed: int, sequence: str, moving_car: bool) -> WorldRecord:
    """The world record (world, trajectory, sensors) of one synthetic RobotCar sequence."""
    if frames < 2:
        raise NightbenchError(f"--frames must be at least 2 (got {frames})")
    span = (frames - 1) * STEREO_PERIOD_US / 1e6
    duration = span + 2 * LEAD_S
    rng = np.random.default_rng([int(seed), 2, int(night)])
    mid = LEAD_S + span / 2
    stop = min(0.25 * span, 3.0)
    stops = [[mid - stop / 2, mid + stop / 2, 2.0, 2.5]] if stop > 0 else []
    profile = random_profile(rng, V_MEAN, stops)
    t0 = sequence_start_us(sequence)
    # a provisional trajectory on a straight path tells how far the drive goes
    probe = Trajectory(Path2D((0, 0, 0), [(1.0, 0.0)]), profile, t0, duration, 1.75, [0.0] * 5)
    length = float(probe.arclength(np.array([duration + 1.0]))[0])
    car = None
    if moving_car:
        t_first = t0 + int(LEAD_S * 1e6)
        s_first = float(probe.arclength(np.array([LEAD_S]))[0])
        car = MovingCar(s_ref=s_first + 45.0, t_ref_us=t_first, speed=-8.0, lateral=-1.75,
                        parts=car_parts(np.random.default_rng([int(seed), 9, int(night)]), headlights=True))
    world = generate_world(seed, length + 60.0, moving_car=car)
    traj = Trajectory(world.path, profile, t0, duration, world.lane_offset,
                      [float(x) for x in rng.uniform(0, 2 * np.pi, 5)])
    meta = {
        "format": METADATA_FORMAT, "format_version": 1, "kind": "robotcar", "key": sequence,
        "condition": "night" if night else "day",
        "world": world.to_dict(), "trajectory": traj.to_dict(),
        "T_world_S": T_world_S_robotcar(seed).tolist(),
        "world_frame": "north-east-down (as gps/ins.csv northing, easting, down)",
        "vehicle": {"T_base_vehicle": T_BASE_VEHICLE.tolist(),
                    "frame": "left stereo lens: x forward, y right, z down"},
        "camera": {"K": [[FX, 0.0, CX], [0.0, FY, CY], [0.0, 0.0, 1.0]], "width": WIDTH, "height": HEIGHT,
                   "T_vehicle_camera": G_CAMERA_IMAGE.tolist(), "distortion": list(DISTORTION),
                   "distortion_model": "radial: r_d = r (1 + k1 r^2 + k2 r^4) in normalised coordinates"},
        "lidar": {**LMS_PARAMS, "T_vehicle_lidar": se3_from_xyzrpy(LMS_FRONT_XYZRPY).tolist()},
        "ins": {"T_vehicle_ins": se3_from_xyzrpy(INS_XYZRPY).tolist()},
        "seed": int(seed),
    }
    return WorldRecord(meta)


def _timestamps(rng: np.random.Generator, start_us: int, end_us: int, period_us: int, jitter_us: int) -> np.ndarray:
    n = (end_us - start_us) // period_us + 1
    t = start_us + period_us * np.arange(n, dtype=np.int64)
    if jitter_us:
        t = t + rng.integers(-jitter_us, jitter_us + 1, n)
    return t[(t >= start_us) & (t <= end_us)]


def _timestamps_text(t: np.ndarray, t0: int) -> str:
    chunk = 1 + ((t - t0) // int(CHUNK_S * 1e6))
    return "".join(f"{ti} {ci}\n" for ti, ci in zip(t.tolist(), chunk.tolist()))


CALIBRATION_FILES = ["extrinsics/stereo.txt", "extrinsics/lms_front.txt", "extrinsics/ins.txt",
                     "models/stereo_wide_left.txt", "models/stereo_wide_left_distortion_lut.bin"]


def write_calibration(root: Path) -> None:
    """extrinsics/*.txt, models/stereo_wide_left.txt and the undistortion LUT (skipped when already identical)."""
    files = {
        "extrinsics/stereo.txt": "0 0 0 0 0 0\n",
        "extrinsics/lms_front.txt": " ".join(f"{v:.6f}" for v in LMS_FRONT_XYZRPY) + "\n",
        "extrinsics/ins.txt": " ".join(f"{v:.6f}" for v in INS_XYZRPY) + "\n",
        "models/stereo_wide_left.txt": f"{FX:.6f} {FY:.6f} {CX:.6f} {CY:.6f}\n"
        + "".join(" ".join(f"{v:.6f}" for v in row) + "\n" for row in G_CAMERA_IMAGE),
    }
    for rel, text in files.items():
        p = root / rel
        if not (p.is_file() and p.read_text() == text):
            atomic.write_text(p, text)
    lut = distortion_lut()
    p = root / "models" / "stereo_wide_left_distortion_lut.bin"
    data = lut.tobytes()
    if not (p.is_file() and p.stat().st_size == len(data) and p.read_bytes() == data):
        atomic.write_bytes(p, data)


def distortion_lut() -> np.ndarray:
    """float64 (2, H*W): for each undistorted pixel (row-major v*W + u) its 0-based position in the raw image."""
    u, v = np.meshgrid(np.arange(WIDTH, dtype=np.float64), np.arange(HEIGHT, dtype=np.float64))
    xd, yd = distort_normalized((u - CX) / FX, (v - CY) / FY, DISTORTION)
    return np.stack([(FX * xd + CX).ravel(), (FY * yd + CY).ravel()])


def ins_rows(record: WorldRecord, t: np.ndarray) -> str:
    """gps/ins.csv text (header + one row per timestamp) from exact poses of the INS sensor."""
    T_vehicle_ins = np.asarray(record.meta["ins"]["T_vehicle_ins"])
    T_world_ins = record.T_world_vehicle(t) @ T_vehicle_ins
    xyzrpy = xyzrpy_from_se3(T_world_ins)
    dt = 1000
    p_plus = (record.T_world_vehicle(t + dt) @ T_vehicle_ins)[:, :3, 3]
    p_minus = (record.T_world_vehicle(t - dt) @ T_vehicle_ins)[:, :3, 3]
    vel = (p_plus - p_minus) / (2 * dt / 1e6)
    north, east, down = xyzrpy[:, 0], xyzrpy[:, 1], xyzrpy[:, 2]
    lat = LAT_LON_ORIGIN[0] + (north - UTM_ORIGIN[0]) / 111230.0
    lon = LAT_LON_ORIGIN[1] + (east - UTM_ORIGIN[1]) / (111320.0 * np.cos(np.deg2rad(LAT_LON_ORIGIN[0])))
    out = io.StringIO()
    out.write("timestamp,ins_status,latitude,longitude,altitude,northing,easting,down,utm_zone,"
              "velocity_north,velocity_east,velocity_down,roll,pitch,yaw\n")
    for i in range(len(t)):
        out.write(f"{t[i]},INS_SOLUTION_GOOD,{lat[i]:.9f},{lon[i]:.9f},{-down[i]:.6f},{north[i]:.6f},"
                  f"{east[i]:.6f},{down[i]:.6f},30U,{vel[i, 0]:.6f},{vel[i, 1]:.6f},{vel[i, 2]:.6f},"
                  f"{xyzrpy[i, 3]:.9f},{xyzrpy[i, 4]:.9f},{xyzrpy[i, 5]:.9f}\n")
    return out.getvalue()


def vo_rows(record: WorldRecord, t: np.ndarray) -> str:
    """vo/vo.csv: pose of each frame (source, later) in the previous frame (destination), exact."""
    T = record.T_S_vehicle(t)  # relative poses are frame-independent; the scene frame avoids UTM round-off
    rel = np.zeros((len(t) - 1, 4, 4))
    R0t = np.swapaxes(T[:-1, :3, :3], 1, 2)
    rel[:, :3, :3] = R0t @ T[1:, :3, :3]
    rel[:, :3, 3] = np.einsum("nij,nj->ni", R0t, T[1:, :3, 3] - T[:-1, :3, 3])  # exactly 0 when standing still
    rel[:, 3, 3] = 1.0
    v = xyzrpy_from_se3(rel)
    out = io.StringIO()
    out.write("source_timestamp,destination_timestamp,x,y,z,roll,pitch,yaw\n")
    for i in range(len(v)):
        out.write(f"{t[i + 1]},{t[i]}," + ",".join(f"{x:.12g}" for x in v[i]) + "\n")
    return out.getvalue()


def lms_scan_bytes(record: WorldRecord, t_us: int) -> bytes:
    """One lms_front scan: float64 (x, y, reflectance) per return; no return within range = (0, 0, 0)."""
    pts, valid, prim = record.lidar_cast(t_us)
    boxes = record.world.boxes_at(t_us)
    albedo = np.full(len(prim), 0.21)
    onbox = prim > 0
    albedo[onbox] = boxes.color[prim[onbox] - 1].mean(axis=1)
    refl = np.where(valid, 200.0 + 1200.0 * albedo, 0.0)
    return np.stack([pts[:, 0], pts[:, 1], refl], axis=1).astype("<f8").tobytes()


def _complete(record: Mapping[str, Any]) -> bool:
    """``synth_world.json`` is written first with ``"complete": false`` (the truth is usable while the images are
    written) and rewritten last with ``"complete": true``."""
    return record.get("complete") is True


# The output folder of one sequence, under the one output-folder policy (nightbench.io.outdir): the metadata file
# is its record; the calibration under ROOT is shared by every sequence and rewritten only when it differs.
SEQUENCE_OUTPUT = OutputSpec(
    what="synthetic RobotCar sequence", record=ROBOTCAR_METADATA, finished=_complete,
    owned=("stereo/left/*.png", "stereo.timestamps", "lms_front/*.bin", "lms_front.timestamps", "gps/ins.csv",
           "vo/vo.csv"))


def _parameters(night: bool, frames: int, seed: int, sequence: str, moving_car: bool,
                render_scale: float) -> dict[str, Any]:
    """The parameters recorded in the metadata (and compared by ``resume``); render_scale only when not 1."""
    params: dict[str, Any] = {"night": bool(night), "frames": int(frames), "seed": int(seed), "sequence": sequence,
                              "moving_car": bool(moving_car)}
    if render_scale != 1:
        params["render_scale"] = float(render_scale)
    return params


def write_robotcar_logs(out_dir: str | Path, night: bool = False, frames: int = 64, seed: int = 0,
                        sequence: str | None = None, *, moving_car: bool = False, render_scale: float = 1.0,
                        resume: bool = False, force: bool = False, progress: bool = True) -> Path:
    """Render one synthetic RobotCar sequence into ``out_dir`` (the RobotCar ROOT) and return ``out_dir``.

    ``frames`` stereo frames at ~16 Hz; INS and LiDAR logs extend 6.5 s beyond both ends; the car stops in the
    middle of the image span. ``<sequence>/synth_world.json`` is written first (``"complete": false``) and
    rewritten last with the file manifest (``"complete": true``). The sequence folder follows the one output-folder
    policy (docs/architecture.md): an existing sequence is refused unless ``force`` (rewrite) or ``resume`` with
    the same parameters (finished: kept as is; unfinished: continued, keeping written files); a folder holding
    files nightbench did not write is never touched. ``render_scale``: see
    :class:`~nightbench.synth.render.FrameRenderer` (recorded in the parameters when not 1).
    """
    root = Path(out_dir)
    render_scale = check_render_scale(render_scale)
    sequence = sequence or (NIGHT_SEQUENCE if night else DAY_SEQUENCE)
    if frames < 2:
        raise NightbenchError(f"--frames must be at least 2 (got {frames})")
    sequence_start_us(sequence)  # a bad name is refused before anything is written
    params = _parameters(night, frames, seed, sequence, moving_car, render_scale)
    with OutputDir(root / sequence, SEQUENCE_OUTPUT, params, Flags(resume=resume, force=force)) as out:
        if out.report_kept(progress):
            return root
        keep_freed_memory()
        started = time.perf_counter()
        record = robotcar_record(night, frames, seed, sequence, moving_car)
        times = _sequence_times(record, seed, night, frames)
        meta = {**record.meta, "provenance": provenance("nightbench synth robotcar", params), "complete": False}
        atomic.write_json(out.root / ROBOTCAR_METADATA, meta)  # truth is usable from here on
        _write_sequence(root, out, record, times, night, seed, render_scale, progress)
        out.write_record(_finished_meta(root, out.root, meta, record, times))
    if progress:
        t_img, t_lms, t_ins = times
        print(f"synth robotcar: {sequence} ({'night' if night else 'day'}), {frames} frames, "
              f"{len(t_lms)} scans, {len(t_ins)} INS rows in {time.perf_counter() - started:.1f} s -> {out.root}",
              file=sys.stderr)
    return root


def _sequence_times(record: WorldRecord, seed: int, night: bool, frames: int
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """UNIX-microsecond timestamps of the stereo frames, the LiDAR scans and the INS rows (seeded jitter)."""
    t0 = record.trajectory.t0_us
    t_end = t0 + int(round(record.trajectory.duration * 1e6))
    rng = np.random.default_rng([int(seed), 3, int(night)])
    t_img = t0 + int(LEAD_S * 1e6) + STEREO_PERIOD_US * np.arange(frames, dtype=np.int64)
    t_img = t_img + rng.integers(-400, 401, frames)
    t_lms = _timestamps(rng, t0 + 500_000, t_end - 500_000, LMS_PERIOD_US, 150)
    t_ins = _timestamps(rng, t0, t_end, INS_PERIOD_US, 40)
    t_ins[0], t_ins[-1] = t0, t_end  # the INS log spans the whole trajectory
    return t_img, t_lms, t_ins


def _write_sequence(root: Path, out: OutputDir, record: WorldRecord, times: tuple[np.ndarray, ...], night: bool,
                    seed: int, render_scale: float, progress: bool) -> None:
    """Calibration (under ROOT), the timestamp files, INS and VO logs, the LiDAR scans and the Bayer images of
    one sequence; a continued run keeps the scans and images already written."""
    seq_dir, (t_img, t_lms, t_ins) = out.root, times
    t0, sequence = record.trajectory.t0_us, seq_dir.name
    write_calibration(root)
    atomic.write_text(seq_dir / "stereo.timestamps", _timestamps_text(t_img, t0))
    atomic.write_text(seq_dir / "lms_front.timestamps", _timestamps_text(t_lms, t0))
    atomic.write_text(seq_dir / "gps" / "ins.csv", ins_rows(record, t_ins))
    atomic.write_text(seq_dir / "vo" / "vo.csv", vo_rows(record, t_img))
    lms_dir = seq_dir / "lms_front"
    for t in tqdm(t_lms.tolist(), desc=f"synth {sequence} lms_front", unit="scan", file=sys.stderr,
                  disable=not progress, leave=False):
        p = lms_dir / f"{t}.bin"
        if not (out.continuing and p.is_file()):
            write_data_file(p, lms_scan_bytes(record, t))
    renderer = FrameRenderer(record, "night" if night else "day", seed, render_scale)
    img_dir = seq_dir / "stereo" / "left"
    for k, t in enumerate(tqdm(t_img.tolist(), desc=f"synth {sequence} stereo", unit="frame", file=sys.stderr,
                               disable=not progress)):
        p = img_dir / f"{t}.png"
        if not (out.continuing and p.is_file()):
            write_data_file(p, encode_image(".png", renderer.raw_bayer(t, k)))


def _finished_meta(root: Path, seq_dir: Path, meta: dict[str, Any], record: WorldRecord,
                   times: tuple[np.ndarray, ...]) -> dict[str, Any]:
    """The metadata written last: ``complete``, the timestamps' spans, the stationary frames and the manifests of
    the sequence's files and of the calibration (relative to ROOT)."""
    t_img, t_lms, t_ins = times
    files = [f for f in seq_dir.rglob("*") if f.is_file() and f.name != ROBOTCAR_METADATA
             and not f.name.startswith(".")]
    manifest = build_manifest(seq_dir, [f.relative_to(seq_dir) for f in files])
    span = {name: {"first": int(t[0]), "last": int(t[-1]), "count": int(len(t))}
            for name, t in (("stereo", t_img), ("lms_front", t_lms), ("ins", t_ins))}
    stationary = int(np.sum(record.trajectory.speed(record.trajectory.seconds(t_img)) == 0.0))
    return {**meta, "complete": True, "timestamps": span, "stationary_frames": stationary, "manifest": manifest,
            "manifest_hash": manifest_hash(manifest), "calibration_manifest": build_manifest(root, CALIBRATION_FILES)}
