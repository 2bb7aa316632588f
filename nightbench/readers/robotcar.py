"""Readers for every Oxford RobotCar file the builder uses, laid out as the official download and SDK have them.

- ``<sensor>.timestamps``: one ``<t> <chunk>`` line per frame (t = int64 UNIX microseconds).
- ``stereo/left/<t>.png``: single-channel uint8 raw Bayer mosaic, GBRG order, lens-distorted.
- ``lms_front/<t>.bin``: float64 interleaved ``(x, y, reflectance)`` per return in the laser frame (z = 0).
- ``gps/ins.csv``: 50 Hz INS log (UTM northing/easting/down in metres, roll/pitch/yaw in radians).
- ``vo/vo.csv``: relative 6-DoF poses between consecutive stereo frames.
- ``extrinsics/<sensor>.txt``: one line ``x y z roll pitch yaw`` (the sensor's pose in the vehicle frame).
- ``models/<camera>.txt`` (``fx fy cx cy`` and the 4x4 ``G_camera_image``) and ``models/<camera>_distortion_lut.bin``.

Every problem raises :class:`~nightbench.errors.NightbenchError` naming the file.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from nightbench import facts
from nightbench.errors import NightbenchError
from nightbench.geometry.transforms import se3_from_xyzrpy
from nightbench.io.structured import read_text

INS_COLUMNS = ["timestamp", "ins_status", "latitude", "longitude", "altitude", "northing", "easting", "down",
               "utm_zone", "velocity_north", "velocity_east", "velocity_down", "roll", "pitch", "yaw"]
VO_COLUMNS = ["source_timestamp", "destination_timestamp", "x", "y", "z", "roll", "pitch", "yaw"]
LMS_RECORD_BYTES = 24  # three float64 per return
IMAGE_WIDTH, IMAGE_HEIGHT = facts.ROBOTCAR_IMAGE_SIZE


def _require_file(path: Path, what: str) -> Path:
    if not path.is_file():
        raise NightbenchError(f"{what} is missing", path)
    return path


def check_sorted_unique(t: np.ndarray, path: Path, what: str = "timestamps") -> None:
    """Raise when ``t`` (int64, (N,)) is not strictly increasing, naming the first offending line."""
    if len(t) < 2:
        return
    d = np.diff(t)
    bad = np.flatnonzero(d <= 0)
    if len(bad):
        i = int(bad[0]) + 1
        kind = "duplicated" if d[bad[0]] == 0 else "unsorted"
        raise NightbenchError(f"{kind} {what}: entry {i + 1} ({t[i]}) does not come after entry {i} ({t[i - 1]})",
                              path)


# --- timestamps -----------------------------------------------------------------------------------
def read_timestamps(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Read a ``.timestamps`` file: (timestamps int64 (N,) microseconds, chunk numbers int64 (N,)).

    Timestamps must be strictly increasing (unsorted or duplicated lines are an error).
    """
    path = _require_file(Path(path), "timestamps file")
    ts, chunks = [], []
    for lineno, line in enumerate(read_text(path, "timestamps file").splitlines(), 1):
        parts = line.split()
        if not parts:
            continue
        try:
            ts.append(int(parts[0]))
            chunks.append(int(parts[1]) if len(parts) > 1 else 0)
        except ValueError:
            raise NightbenchError(f"line {lineno} is not '<timestamp> <chunk>': {line.strip()[:60]!r}", path) from None
    if not ts:
        raise NightbenchError("timestamps file is empty", path)
    t = np.asarray(ts, dtype=np.int64)
    check_sorted_unique(t, path)
    return t, np.asarray(chunks, dtype=np.int64)


# --- images ---------------------------------------------------------------------------------------
def read_bayer(path: str | Path, width: int = IMAGE_WIDTH, height: int = IMAGE_HEIGHT) -> np.ndarray:
    """Read a raw Bayer PNG as uint8 (height, width); errors for a missing, undecodable or mis-sized file."""
    import cv2

    from nightbench.io.images import read_image_strict

    raw = read_image_strict(path, cv2.IMREAD_UNCHANGED, missing="image listed in stereo.timestamps is missing")
    if raw.ndim != 2 or raw.dtype != np.uint8:
        raise NightbenchError(f"expected a single-channel uint8 Bayer image, got shape {raw.shape} {raw.dtype}", path)
    if raw.shape != (height, width):
        raise NightbenchError(f"expected a {width}x{height} image, got {raw.shape[1]}x{raw.shape[0]}", path)
    return raw


def demosaic_gbrg(raw: np.ndarray) -> np.ndarray:
    """Demosaic a GBRG Bayer mosaic (H, W) uint8 into RGB (H, W, 3) uint8 with OpenCV's bilinear method."""
    import cv2

    return cv2.cvtColor(raw, cv2.COLOR_BayerGBRG2RGB)


# --- LiDAR ----------------------------------------------------------------------------------------
def read_lms_scan(path: str | Path) -> np.ndarray:
    """Read one 2-D LMS scan: (N, 3) float64 rows ``(x, y, reflectance)`` in the laser frame (metres), read-only.

    One open and one read per file (a GT frame reads about 400 of them)."""
    try:
        with open(path, "rb") as f:
            data = f.read()
    except (FileNotFoundError, IsADirectoryError):
        raise NightbenchError("LiDAR scan listed in the timestamps file is missing", path) from None
    if not data or len(data) % LMS_RECORD_BYTES:
        raise NightbenchError(f"truncated scan: {len(data)} bytes is not a positive multiple of {LMS_RECORD_BYTES} "
                              "(3 float64 per return)", path)
    return np.frombuffer(data, dtype="<f8").reshape(-1, 3)


# --- pose logs ------------------------------------------------------------------------------------
@dataclass(frozen=True)
class InsLog:
    """An INS log: ``timestamps`` int64 (N,) microseconds and ``xyzrpy`` (N, 6) = northing, easting, down
    (metres, UTM) and roll, pitch, yaw (radians). ``T_world_ins`` are the (N, 4, 4) poses of the INS."""

    path: Path
    timestamps: np.ndarray
    xyzrpy: np.ndarray
    status: np.ndarray = field(repr=False)

    @property
    def T_world_ins(self) -> np.ndarray:
        return se3_from_xyzrpy(self.xyzrpy)


def _read_csv(path: Path, columns: list[str], what: str):
    import pandas as pd

    _require_file(path, what)
    try:
        df = pd.read_csv(path)
    except Exception as exc:  # pandas raises several parser error types
        raise NightbenchError(f"cannot parse CSV ({type(exc).__name__}: {exc})", path) from None
    missing = [c for c in columns if c not in df.columns]
    if missing:
        raise NightbenchError(f"header lacks column(s) {', '.join(missing)}", path)
    if len(df) == 0:
        raise NightbenchError(f"{what} has no rows", path)
    return df


def _numeric(df, cols: list[str], path: Path) -> np.ndarray:
    import pandas as pd

    block = df[cols].apply(pd.to_numeric, errors="coerce").to_numpy(dtype=np.float64)
    bad = ~np.isfinite(block)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise NightbenchError(f"row {r + 2}: column {cols[c]} is not a finite number", path)
    return block


def _int_column(df, col: str, path: Path) -> np.ndarray:
    import pandas as pd

    s = pd.to_numeric(df[col], errors="coerce")
    if s.isna().any():
        raise NightbenchError(f"row {int(np.flatnonzero(s.isna().to_numpy())[0]) + 2}: {col} is not an integer", path)
    return s.to_numpy(dtype=np.int64)


def read_ins(path: str | Path) -> InsLog:
    """Read ``gps/ins.csv`` once (vectorized); timestamps must be strictly increasing."""
    path = Path(path)
    df = _read_csv(path, INS_COLUMNS, "INS log")
    t = _int_column(df, "timestamp", path)
    check_sorted_unique(t, path)
    xyzrpy = _numeric(df, ["northing", "easting", "down", "roll", "pitch", "yaw"], path)
    return InsLog(path, t, xyzrpy, df["ins_status"].astype(str).to_numpy())


@dataclass(frozen=True)
class VoLog:
    """A VO log: per row the pose of the source (later) frame in the destination (earlier) frame.

    ``source``, ``destination``: int64 (N,) microseconds; ``xyzrpy`` (N, 6).
    """

    path: Path
    source: np.ndarray
    destination: np.ndarray
    xyzrpy: np.ndarray

    def absolute(self) -> tuple[np.ndarray, np.ndarray]:
        """Chain the rows into absolute poses ``P_k = P_{k-1} @ T(row_k)``, with ``P_0 = I`` at the first
        destination time: (timestamps (N+1,), T_origin_vehicle (N+1, 4, 4))."""
        rel = se3_from_xyzrpy(self.xyzrpy)
        P = np.empty((len(rel) + 1, 4, 4))
        P[0] = np.eye(4)
        for k in range(len(rel)):  # a sequential product: inherently a scan over the rows
            P[k + 1] = P[k] @ rel[k]
        return np.concatenate([self.destination[:1], self.source]), P


def read_vo(path: str | Path) -> VoLog:
    """Read ``vo/vo.csv``; rows must chain (each destination is the previous source) in increasing time."""
    path = Path(path)
    df = _read_csv(path, VO_COLUMNS, "VO log")
    src = _int_column(df, "source_timestamp", path)
    dst = _int_column(df, "destination_timestamp", path)
    check_sorted_unique(src, path, "source timestamps")
    broken = np.flatnonzero(dst[1:] != src[:-1])
    if len(broken):
        i = int(broken[0]) + 1
        raise NightbenchError(f"row {i + 2}: destination_timestamp {dst[i]} is not the previous row's "
                              f"source_timestamp {src[i - 1]} (the VO chain is broken)", path)
    if np.any(dst >= src):
        i = int(np.flatnonzero(dst >= src)[0])
        raise NightbenchError(f"row {i + 2}: source_timestamp must be later than destination_timestamp", path)
    return VoLog(path, src, dst, _numeric(df, ["x", "y", "z", "roll", "pitch", "yaw"], path))


# --- calibration ----------------------------------------------------------------------------------
def read_extrinsics(path: str | Path) -> np.ndarray:
    """Read ``extrinsics/<sensor>.txt`` (``x y z roll pitch yaw``) as a 4x4 transform (the SDK's
    ``build_se3_transform``): ``T_vehicle_sensor`` for lms_front/ins, ``T_camera_vehicle`` for stereo."""
    path = _require_file(Path(path), "calibration file")
    try:
        values = [float(v) for v in read_text(path, "calibration file").split()]
    except ValueError:
        raise NightbenchError("expected six numbers 'x y z roll pitch yaw'", path) from None
    if len(values) != 6 or not np.all(np.isfinite(values)):
        raise NightbenchError(f"expected six numbers 'x y z roll pitch yaw', got {len(values)}", path)
    return se3_from_xyzrpy(np.array(values))


@dataclass(frozen=True)
class CameraModel:
    """A RobotCar camera model: pinhole intrinsics of the undistorted image, ``G_camera_image`` (4x4, image
    axes z-forward/x-right/y-down to camera axes x-forward/y-right/z-down) and the undistortion maps.

    ``map_x``/``map_y``: float32 (H, W), for every undistorted pixel the 0-based position in the raw image.
    """

    name: str
    fx: float
    fy: float
    cx: float
    cy: float
    G_camera_image: np.ndarray = field(repr=False)
    map_x: np.ndarray = field(repr=False)
    map_y: np.ndarray = field(repr=False)
    files: tuple[Path, ...] = ()

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def width(self) -> int:
        return self.map_x.shape[1]

    @property
    def height(self) -> int:
        return self.map_x.shape[0]

    def undistort(self, image: np.ndarray) -> np.ndarray:
        """Undistort an (H, W) or (H, W, C) image with one bilinear remap (pixels outside the raw image = 0)."""
        import cv2

        return cv2.remap(image, self.map_x, self.map_y, interpolation=cv2.INTER_LINEAR,
                         borderMode=cv2.BORDER_CONSTANT, borderValue=0)


def read_camera_model(models_dir: str | Path, name: str = "stereo_wide_left", width: int = IMAGE_WIDTH,
                      height: int = IMAGE_HEIGHT) -> CameraModel:
    """Read ``<models_dir>/<name>.txt`` and ``<name>_distortion_lut.bin``; precompute the remap maps once."""
    models_dir = Path(models_dir)
    txt = _require_file(models_dir / f"{name}.txt", "camera model file")
    rows = [ln.split() for ln in read_text(txt, "camera model file").splitlines() if ln.strip()]
    try:
        intr = [float(v) for v in rows[0]]
        G = np.array([[float(v) for v in r] for r in rows[1:5]])
    except (ValueError, IndexError):
        raise NightbenchError("expected 'fx fy cx cy' then four rows of the 4x4 G_camera_image", txt) from None
    if len(intr) != 4 or G.shape != (4, 4):
        raise NightbenchError("expected 'fx fy cx cy' then four rows of the 4x4 G_camera_image", txt)
    lut_path = _require_file(models_dir / f"{name}_distortion_lut.bin", "distortion LUT")
    expected = 2 * width * height * 8
    size = lut_path.stat().st_size
    if size != expected:
        raise NightbenchError(f"distortion LUT has {size} bytes, expected {expected} "
                              f"(2 x {width} x {height} float64 for a {width}x{height} camera)", lut_path)
    lut = np.fromfile(lut_path, dtype="<f8").reshape(2, height, width)
    if not np.all(np.isfinite(lut)):
        raise NightbenchError("distortion LUT contains non-finite values", lut_path)
    return CameraModel(name, *intr, G_camera_image=G, map_x=lut[0].astype(np.float32),
                       map_y=lut[1].astype(np.float32), files=(txt, lut_path))


def read_image(path: str | Path, model: CameraModel) -> np.ndarray:
    """Raw Bayer file -> demosaiced, undistorted RGB (H, W, 3) uint8, as the builder stores it."""
    return model.undistort(demosaic_gbrg(read_bayer(path, model.width, model.height)))
