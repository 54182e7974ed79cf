"""The sequence record every reader returns, and the image, depth and folder helpers the readers share.

A ``Sequence``: ordered frame ids, image paths, intrinsics K (3x3, pixels) of the monocular camera, the optional
stereo partner and baseline (metres, partner to the right), optional ground-truth poses (camera-to-world 4x4 of
the monocular camera, metres) and optional ground-truth depth (metres, 0 = unknown).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import cv2
import numpy as np

from preprocess.utils.errors import DataError

IMAGE_EXTS = (".png", ".jpg", ".jpeg")


@dataclass
class Sequence:
    dataset: str
    name: str
    format: str
    frame_ids: list[str]
    image_paths: list[Path]
    K: np.ndarray
    image_size: tuple[int, int]  # (width, height) in pixels
    stereo_paths: list[Path] | None = None
    baseline: float | None = None
    poses: np.ndarray | None = None  # (N, 4, 4) camera-to-world
    timestamps: np.ndarray | None = None
    depth_loader: Callable[[int], np.ndarray] | None = field(default=None, repr=False)
    extra: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.frame_ids)

    def depth(self, i: int) -> np.ndarray | None:
        """Ground-truth depth of frame i, (H, W) float32 metres, 0 = unknown; None if the sequence has none."""
        return None if self.depth_loader is None else self.depth_loader(i)


def read_image(path, gray: bool = False) -> np.ndarray:
    """Read an 8-bit image as stored: (H, W) grayscale or (H, W, 3) colour, BGR as OpenCV; an alpha channel is
    dropped (BGRA -> BGR; OpenCV reads a grey + alpha PNG as BGRA) and an EXIF orientation is ignored, so that
    every stage sees the same pixels and size. ``gray``: converted to (H, W). A missing or unreadable file
    raises DataError."""
    path = Path(path)
    if not path.is_file():
        raise DataError(path, "image file not found")
    if path.stat().st_size == 0:
        raise DataError(path, "image file is empty (0 bytes)")
    flags = cv2.IMREAD_GRAYSCALE | cv2.IMREAD_IGNORE_ORIENTATION if gray else cv2.IMREAD_UNCHANGED
    img = cv2.imread(str(path), flags)
    if img is None:
        raise DataError(path, "image file is corrupt or not an image OpenCV can decode")
    if img.dtype != np.uint8:
        raise DataError(path, f"expected an 8-bit image, got {img.dtype}")
    if img.ndim == 3 and img.shape[2] in (1, 2):
        img = np.ascontiguousarray(img[:, :, 0])
    elif img.ndim == 3 and img.shape[2] == 4:
        img = np.ascontiguousarray(img[:, :, :3])
    if img.ndim != 2 and not (img.ndim == 3 and img.shape[2] == 3):
        raise DataError(path, f"image of shape {img.shape}: expected grey or colour (1 or 3 channels)")
    return img


def image_channels(img: np.ndarray) -> int:
    """1 (grey) or 3 (colour) for an image from ``read_image``."""
    return 1 if img.ndim == 2 else int(img.shape[2])


def check_frame(path, img: np.ndarray, first_size, first_channels: int, what: str = "image") -> None:
    """A DataError naming ``path`` unless ``img`` has the size (width, height) and channel count of the
    sequence's first frame: a mixed folder (grey and colour, two sizes) fails here, not in a later stage."""
    size = (int(img.shape[1]), int(img.shape[0]))
    if size != tuple(first_size):
        raise DataError(
            path, f"{what} is {size[0]}x{size[1]}, the sequence's first frame is {first_size[0]}x{first_size[1]}"
        )
    if image_channels(img) != first_channels:
        raise DataError(
            path, f"{what} has {image_channels(img)} channels, the sequence's first frame has {first_channels}"
        )


def file_stamp(path) -> list:
    """[file name, bytes, mtime_ns] of a file (symlinks followed): what says that a frame changed."""
    st = Path(path).stat()
    return [Path(path).name, int(st.st_size), int(st.st_mtime_ns)]


def read_depth_png(path) -> np.ndarray:
    """KITTI depth PNG (uint16, metres x 256, 0 = unknown) -> float32 metres."""
    raw = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if raw is None or raw.dtype != np.uint16:
        raise DataError(path, "not a 16-bit KITTI depth PNG")
    return raw.astype(np.float32) / 256.0


def write_depth_png(path, depth: np.ndarray) -> None:
    """float metres -> KITTI depth PNG; depths outside (0, 255.99] are written as 0 (unknown)."""
    d = np.asarray(depth, dtype=np.float64)
    ok = np.isfinite(d) & (d > 0) & (d < 65535 / 256.0)
    raw = np.where(ok, np.round(d * 256.0), 0).astype(np.uint16)
    if not cv2.imwrite(str(path), raw):
        raise DataError(path, "could not write depth PNG")


def list_images(folder: Path) -> list[Path]:
    if not folder.is_dir():
        raise DataError(folder, "image folder not found")
    files = sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_EXTS)
    if not files:
        raise DataError(folder, "no images (.png/.jpg) in folder")
    return files


def check_consecutive(folder: Path, files: list[Path]) -> None:
    stems = [p.stem for p in files]
    if not all(s.isascii() and s.isdigit() for s in stems):
        bad = next(s for s in stems if not (s.isascii() and s.isdigit()))
        raise DataError(folder, f"image name {bad!r} is not a frame number")
    idx = np.array([int(s) for s in stems])
    gaps = np.nonzero(np.diff(idx) != 1)[0]
    if len(gaps):
        g = gaps[0]
        raise DataError(
            folder, f"frames are not consecutive: {files[g].name} is followed by {files[g + 1].name} (missing frame?)"
        )


def image_size(path: Path) -> tuple[int, int]:
    img = read_image(path)
    return int(img.shape[1]), int(img.shape[0])


def frame_range(ds: dict, n: int, where: Path) -> range:
    start, stop = ds.get("frames") or (0, n)
    if stop > n:
        raise DataError(where, f"manifest frames [{start}, {stop}) exceed the {n} frames available")
    return range(start, stop)


def camera_index(camera: str) -> int:
    return int(camera[-1])


def stereo_partner(out: Sequence, folder: Path, t_cam: np.ndarray, t_stereo: np.ndarray, calib: Path, names) -> None:
    """Set the stereo partner of ``out``: its images (same file names in ``folder``) and the baseline (metres)
    from the two projections' translations ``t_cam`` and ``t_stereo`` (``kitti.split_projection``); the partner
    must lie to the right of the camera (``names``: the two cameras, for the message)."""
    spaths = [folder / p.name for p in out.image_paths]
    missing = [p for p in spaths if not p.is_file()]
    if missing:
        raise DataError(missing[0], "stereo image missing for this frame")
    out.stereo_paths = spaths
    out.baseline = float(t_cam[0] - t_stereo[0])
    if out.baseline <= 0:
        raise DataError(calib, f"{names[1]} is not to the right of {names[0]} (baseline {out.baseline:.3f} m)")
