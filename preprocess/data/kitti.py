"""KITTI file formats: calibration, pose files, timestamps, velodyne scans, OXTS.

Conventions: poses are camera-to-world 4x4 (KITTI odometry ``poses/SS.txt`` rows are row-major 3x4
camera-to-world matrices of cam0, metres). Pixels follow OpenCV: (0, 0) is the centre of the top-left pixel.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from preprocess.utils.errors import DataError

# a KITTI raw drive folder's name: DATE_drive_NNNN_sync (group 1: the date folder it lies in)
RAW_DRIVE = re.compile(r"^(\d{4}_\d{2}_\d{2})_drive_\d{4}_sync$")


def read_calib_file(path, required=()) -> dict[str, np.ndarray]:
    """Parse a ``key: numbers`` calibration file into float64 arrays (lines without numbers are kept out).

    ``required`` maps a key to its number count, e.g. ``{"P2": 12}``; a missing key or a wrong count
    raises DataError naming the file and the key. A line of numbers holding a NaN or an infinity (required or
    not) is a DataError naming the file and the line.
    """
    path = Path(path)
    if not path.is_file():
        raise DataError(path, "calibration file not found")
    out: dict[str, np.ndarray] = {}
    lines: dict[str, int] = {}
    for lineno, line in enumerate(read_text_lines(path), 1):
        if ":" not in line:
            if line.strip():
                raise DataError(path, f"line {lineno}: expected 'KEY: numbers', got {line.strip()[:40]!r}")
            continue
        key, value = line.split(":", 1)
        key = key.strip()
        lines[key] = lineno
        try:
            out[key] = np.array([float(v) for v in value.split()], dtype=np.float64)
        except ValueError:
            out[key] = None  # non-numeric entries (calib_time: ...) are allowed unless required
            continue
        if not np.all(np.isfinite(out[key])):
            raise DataError(path, f"line {lineno}: '{key}:' has non-finite numbers ({_first_non_finite(out[key])})")
    for key, count in dict(required).items():
        if key not in out:
            raise DataError(path, f"missing '{key}:' line")
        if out[key] is None or out[key].size != count:
            n = "non-numeric values" if out[key] is None else f"{out[key].size} numbers"
            raise DataError(path, f"line {lines[key]}: malformed '{key}:' line: expected {count} numbers, got {n}")
    return out


def read_text_lines(path: Path) -> list[str]:
    """The lines of a text file; one that is not text (binary, not UTF-8) is a DataError naming it."""
    try:
        return path.read_text(encoding="utf-8").splitlines()
    except UnicodeDecodeError as err:
        raise DataError(path, f"not a text file (byte {err.start} is not UTF-8)") from None


def _first_non_finite(values) -> str:
    return str(next(v for v in np.asarray(values, np.float64).ravel() if not np.isfinite(v)))


def split_projection(P: np.ndarray, where="projection matrix") -> tuple[np.ndarray, np.ndarray]:
    """Split a rectified 3x4 projection P = K [I | t] into K (3x3) and t (3,), the offset of this camera from
    the reference (rectified cam0) frame: x_cam = x_cam0 + t. A K that is no camera matrix (singular, focal
    lengths not positive) is a DataError naming ``where`` (the file and key)."""
    P = np.asarray(P, dtype=np.float64).reshape(3, 4)
    K = P[:, :3].copy()
    if not (K[0, 0] > 0 and K[1, 1] > 0 and abs(np.linalg.det(K)) > 1e-12):
        raise DataError(where, f"not a camera projection: K = {np.round(K, 4).tolist()} (needs fx, fy > 0)")
    t = np.linalg.solve(K, P[:, 3])
    return K, t


def read_poses_file(path, expected: int | None = None) -> np.ndarray:
    """Read a KITTI pose file: N lines of 12 numbers (row-major 3x4 camera-to-world) -> (N, 4, 4) float64."""
    path = Path(path)
    if not path.is_file():
        raise DataError(path, "pose file not found")
    rows = []
    for lineno, line in enumerate(read_text_lines(path), 1):
        if not line.strip():
            continue
        try:
            vals = [float(v) for v in line.split()]
        except ValueError:
            raise DataError(path, f"line {lineno}: not a list of numbers") from None
        if len(vals) != 12:
            raise DataError(path, f"line {lineno}: expected 12 numbers, got {len(vals)}")
        if not np.all(np.isfinite(vals)):
            raise DataError(
                path, f"line {lineno}: pose {len(rows) + 1} has non-finite numbers ({_first_non_finite(vals)})"
            )
        rows.append(vals)
    arr = np.array(rows, dtype=np.float64).reshape(-1, 3, 4)
    if expected is not None and len(arr) != expected:
        raise DataError(path, f"{len(arr)} poses for {expected} frames: the line count must equal the frame count")
    poses = np.tile(np.eye(4), (len(arr), 1, 1))
    poses[:, :3, :] = arr
    return poses


def write_poses_file(path, poses: np.ndarray) -> None:
    """Write (N, 4, 4) camera-to-world poses in the KITTI format (12 numbers per line)."""
    poses = np.asarray(poses)
    with open(path, "w") as f:
        for T in poses:
            f.write(" ".join(f"{v:.9e}" for v in T[:3, :].reshape(-1)) + "\n")


def read_times_file(path, expected: int | None = None) -> np.ndarray:
    """Odometry ``times.txt``: one number (seconds) per line, blank lines skipped; a line that is not one finite
    number is a DataError naming the file and the line."""
    path = Path(path)
    values = []
    for lineno, line in enumerate(read_text_lines(path), 1):
        if not line.strip():
            continue
        try:
            (v,) = (float(x) for x in line.split())
        except ValueError:
            raise DataError(path, f"line {lineno}: expected one number (seconds), got {line.strip()[:40]!r}") from None
        if not np.isfinite(v):
            raise DataError(path, f"line {lineno}: not a finite number ({v})")
        values.append(v)
    t = np.array(values, dtype=np.float64)
    if expected is not None and len(t) != expected:
        raise DataError(path, f"{len(t)} timestamps for {expected} frames")
    return t


def read_raw_timestamps(path) -> np.ndarray:
    """KITTI raw ``timestamps.txt`` (``2011-09-26 13:02:25.594360375``) -> seconds since the first line."""
    path = Path(path)
    secs = []
    for lineno, line in enumerate(read_text_lines(path), 1):
        line = line.strip()
        if not line:
            continue
        try:
            _, clock = line.split(" ")
            h, m, s = clock.split(":")
            value = int(h) * 3600 + int(m) * 60 + float(s)
            if not np.isfinite(value):
                raise ValueError
        except ValueError:
            raise DataError(path, f"line {lineno}: expected 'YYYY-MM-DD HH:MM:SS.fff', got {line[:40]!r}") from None
        secs.append(value)
    secs = np.array(secs)
    return secs - secs[0] if len(secs) else secs


def read_oxts_file(path) -> np.ndarray:
    """One KITTI raw OXTS file (``oxts/data/NNNNNNNNNN.txt``: one line of 30 numbers) -> its first 6 numbers
    (lat, lon in degrees, alt in metres, roll, pitch, yaw in radians), the ones the poses use; a line with
    fewer or non-numeric values, or a NaN / infinity among these six, is a DataError naming the file and line."""
    path = Path(path)
    lines = [(k, ln) for k, ln in enumerate(read_text_lines(path), 1) if ln.strip()]
    if not lines:
        raise DataError(path, "OXTS file is empty")
    lineno, line = lines[0]
    try:
        vals = np.array([float(v) for v in line.split()], dtype=np.float64)
    except ValueError:
        raise DataError(path, f"line {lineno}: not a list of numbers") from None
    if vals.size < 6:
        raise DataError(path, f"line {lineno}: OXTS line has fewer than 6 numbers")
    if not np.all(np.isfinite(vals[:6])):
        raise DataError(
            path, f"line {lineno}: non-finite latitude, longitude, altitude or angle ({_first_non_finite(vals[:6])})"
        )
    return vals[:6]


def read_velodyne(path) -> np.ndarray:
    """A velodyne scan (.bin, float32 x, y, z, reflectance; velodyne frame, metres) -> (N, 4)."""
    path = Path(path)
    data = np.fromfile(path, dtype=np.float32)
    if data.size % 4:
        raise DataError(path, f"velodyne file size {data.size * 4} bytes is not a multiple of 16")
    return data.reshape(-1, 4)


# The pixel a velodyne point lands on in the published KITTI depth protocol: round(projection) - 1, as
# SfMLearner's and monodepth2's generate_depth_map write it (the Eigen-split ground truth of every published table)
KITTI_PIXEL_OFFSET = -1


def project_points_to_depth(
    points_cam: np.ndarray, P: np.ndarray, width: int, height: int, pixel_offset: int = 0
) -> np.ndarray:
    """Sparse depth map (H, W) float32 in metres from 3D points in the rectified reference frame.

    ``P`` is the 3x4 rectified projection of the target camera; the depth is the third coordinate of P X. A
    point lands on the pixel round(projection) + ``pixel_offset`` (0: the nearest pixel centre;
    ``KITTI_PIXEL_OFFSET``: the published protocol); points behind the camera or outside the image are dropped;
    where several land on one pixel the nearest is kept; 0 means no depth.
    """
    pts = np.asarray(points_cam, dtype=np.float64)
    hom = np.hstack([pts[:, :3], np.ones((len(pts), 1))]) @ np.asarray(P).reshape(3, 4).T
    z = hom[:, 2]
    front = z > 1e-3
    hom, z = hom[front], z[front]
    u = np.round(hom[:, 0] / z).astype(np.int64) + pixel_offset
    v = np.round(hom[:, 1] / z).astype(np.int64) + pixel_offset
    inside = (u >= 0) & (u < width) & (v >= 0) & (v < height)
    u, v, z = u[inside], v[inside], z[inside]
    depth = np.full(height * width, np.inf)
    np.minimum.at(depth, v * width + u, z)
    depth[~np.isfinite(depth)] = 0.0
    return depth.reshape(height, width).astype(np.float32)


def velodyne_to_rect_cam0(
    points_velo: np.ndarray, T_cam0_velo: np.ndarray, R_rect: np.ndarray | None = None
) -> np.ndarray:
    """Velodyne points (N, >=3) -> the rectified cam0 frame (N, 3): x = R_rect @ T_cam0_velo @ X_velo."""
    T = np.eye(4)
    if R_rect is not None:
        T[:3, :3] = np.asarray(R_rect).reshape(3, 3)
    T = T @ np.asarray(T_cam0_velo).reshape(4, 4)
    X = np.hstack([points_velo[:, :3].astype(np.float64), np.ones((len(points_velo), 1))])
    return (X @ T.T)[:, :3]


def rigid_from_calib(entry_R: np.ndarray, entry_T: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = np.asarray(entry_R).reshape(3, 3)
    T[:3, 3] = np.asarray(entry_T).reshape(3)
    return T


EARTH_RADIUS = 6378137.0  # metres, as in the KITTI devkit


def oxts_to_imu_poses(oxts: np.ndarray) -> np.ndarray:
    """OXTS rows (lat, lon, alt, roll, pitch, yaw, ...) -> IMU-to-world poses (N, 4, 4), world = first IMU pose.

    Mercator projection with the scale of the first latitude, as in the KITTI raw devkit.
    """
    oxts = np.asarray(oxts, dtype=np.float64)
    scale = np.cos(np.deg2rad(oxts[0, 0]))
    lat, lon, alt, roll, pitch, yaw = (oxts[:, k] for k in range(6))
    tx = scale * np.deg2rad(lon) * EARTH_RADIUS
    ty = scale * EARTH_RADIUS * np.log(np.tan(np.deg2rad(90.0 + lat) / 2.0))
    poses = []
    for i in range(len(oxts)):
        cr, sr, cp, sp, cy, sy = (
            np.cos(roll[i]),
            np.sin(roll[i]),
            np.cos(pitch[i]),
            np.sin(pitch[i]),
            np.cos(yaw[i]),
            np.sin(yaw[i]),
        )
        Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
        Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
        Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
        T = np.eye(4)
        T[:3, :3] = Rz @ Ry @ Rx
        T[:3, 3] = [tx[i], ty[i], alt[i]]
        poses.append(T)
    poses = np.array(poses)
    return np.linalg.inv(poses[0]) @ poses
