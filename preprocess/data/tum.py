"""TUM trajectory files (``t tx ty tz qx qy qz qw`` per line, camera-to-world) and the quaternion conversions."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from preprocess.utils.errors import DataError


def quat_to_matrix(q) -> np.ndarray:
    """(x, y, z, w) unit quaternion (TUM order) -> 3x3."""
    x, y, z, w = np.asarray(q, np.float64) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def matrix_to_quat(R) -> np.ndarray:
    """3x3 -> (x, y, z, w), w >= 0."""
    R = np.asarray(R, np.float64)
    t = np.trace(R)
    if t > 0:
        s = np.sqrt(t + 1.0) * 2
        q = [(R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, 0.25 * s]
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = np.sqrt(1.0 + R[i, i] - R[j, j] - R[k, k]) * 2
        q = [0.0, 0.0, 0.0, (R[k, j] - R[j, k]) / s]
        q[i] = 0.25 * s
        q[j] = (R[j, i] + R[i, j]) / s
        q[k] = (R[k, i] + R[i, k]) / s
    q = np.array(q)
    return q if q[3] >= 0 else -q


def read_tum(path) -> tuple[np.ndarray, np.ndarray]:
    """TUM file (``t tx ty tz qx qy qz qw`` per line, # comments) -> stamps (N,), poses (N, 4, 4). A line that
    is not 8 finite numbers, or whose quaternion has length 0, is a DataError naming the file and the line."""
    path = Path(path)
    if not path.is_file():
        raise DataError(path, "trajectory file not found")
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as err:
        raise DataError(path, f"not a text file (byte {err.start} is not UTF-8)") from None
    stamps, poses = [], []
    for lineno, line in enumerate(text.splitlines(), 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        vals = line.replace(",", " ").split()
        if len(vals) != 8:
            raise DataError(path, f"line {lineno}: expected 8 numbers (t tx ty tz qx qy qz qw), got {len(vals)}")
        try:
            v = np.array(vals, np.float64)
        except ValueError:
            raise DataError(path, f"line {lineno}: not numbers") from None
        if not np.all(np.isfinite(v)):
            bad = next(x for x in v if not np.isfinite(x))
            raise DataError(path, f"line {lineno}: non-finite numbers ({bad})")
        if np.linalg.norm(v[4:]) < 1e-12:
            raise DataError(path, f"line {lineno}: quaternion qx qy qz qw has length 0 (not a rotation)")
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = quat_to_matrix(v[4:]), v[1:4]
        stamps.append(v[0])
        poses.append(T)
    if not poses:
        raise DataError(path, "no poses")
    return np.array(stamps), np.array(poses)


def write_tum(path, stamps, poses) -> None:
    with open(path, "w") as f:
        for t, T in zip(stamps, poses):
            q = matrix_to_quat(T[:3, :3])
            f.write(f"{t:.6f} " + " ".join(f"{v:.9f}" for v in (*T[:3, 3], *q)) + "\n")
