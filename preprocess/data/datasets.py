"""Dataset readers: KITTI odometry, KITTI raw and the embedded synthetic set, one ``Sequence`` each.

Every reader yields the same thing per sequence: ordered frame ids, image paths, intrinsics K (3x3, pixels)
of the monocular camera, the optional stereo partner and baseline (metres, partner to the right), optional
ground-truth poses (camera-to-world 4x4 of the monocular camera, metres) and optional ground-truth depth
(metres, 0 = unknown).

Layouts:
- kitti_odometry / synthetic: ``ROOT/sequences/SS/image_N/NNNNNN.png``, ``ROOT/sequences/SS/calib.txt``
  (P0..P3, optional Tr), optional ``times.txt``, optional ``ROOT/poses/SS.txt``, optional depth as KITTI depth
  PNGs (uint16, metres x 256) in ``ROOT/sequences/SS/depth_N/`` or velodyne scans in ``velodyne/``.
- kitti_raw: ``ROOT/DATE/DATE_drive_XXXX_sync/image_0N/data/*.png``, ``ROOT/DATE/calib_cam_to_cam.txt``,
  ``calib_velo_to_cam.txt`` (+ ``calib_imu_to_velo.txt`` and ``oxts/data`` for poses), ``velodyne_points/data``.
- image_folder: ``ROOT/SEQ/*.png|*.jpg`` with K (and optional lens distortion and poses) from the manifest
  (``preprocess.data.image_folder``).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import cv2
import numpy as np

from preprocess.data import kitti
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


def _list_images(folder: Path) -> list[Path]:
    if not folder.is_dir():
        raise DataError(folder, "image folder not found")
    files = sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_EXTS)
    if not files:
        raise DataError(folder, "no images (.png/.jpg) in folder")
    return files


def _check_consecutive(folder: Path, files: list[Path]) -> None:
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


def _image_size(path: Path) -> tuple[int, int]:
    img = read_image(path)
    return int(img.shape[1]), int(img.shape[0])


def _frame_range(ds: dict, n: int, where: Path) -> range:
    start, stop = ds.get("frames") or (0, n)
    if stop > n:
        raise DataError(where, f"manifest frames [{start}, {stop}) exceed the {n} frames available")
    return range(start, stop)


def _camera_index(camera: str) -> int:
    return int(camera[-1])


def load_odometry_sequence(ds: dict, dataset: str, seq: str) -> Sequence:
    """KITTI odometry layout (also the synthetic set's)."""
    root = Path(ds["root"])
    seq_dir = root / "sequences" / seq
    if not seq_dir.is_dir():
        raise DataError(seq_dir, "sequence folder not found")
    cam = _camera_index(ds["camera"])
    stereo = ds.get("stereo_camera")
    required = {f"P{cam}": 12}
    if stereo:
        required[f"P{_camera_index(stereo)}"] = 12
    calib = kitti.read_calib_file(seq_dir / "calib.txt", required)
    K, t_cam = kitti.split_projection(calib[f"P{cam}"], f"{seq_dir / 'calib.txt'}: P{cam}")
    files_all = _list_images(seq_dir / ds["camera"])
    _check_consecutive(seq_dir / ds["camera"], files_all)
    n = len(files_all)
    keep = _frame_range(ds, n, seq_dir / ds["camera"])
    files = [files_all[i] for i in keep]
    out = Sequence(dataset, seq, ds["format"], [p.stem for p in files], files, K, _image_size(files[0]))
    out.extra["P"] = calib[f"P{cam}"].reshape(3, 4)
    if stereo:
        sdir = seq_dir / stereo
        spaths = [sdir / p.name for p in files]
        missing = [p for p in spaths if not p.is_file()]
        if missing:
            raise DataError(missing[0], "stereo image missing for this frame")
        _, t_st = kitti.split_projection(
            calib[f"P{_camera_index(stereo)}"], f"{seq_dir / 'calib.txt'}: P{_camera_index(stereo)}"
        )
        out.stereo_paths = spaths
        out.baseline = float(t_cam[0] - t_st[0])
        if out.baseline <= 0:
            raise DataError(
                seq_dir / "calib.txt", f"{stereo} is not to the right of {ds['camera']} (baseline {out.baseline:.3f} m)"
            )
    pose_file = root / "poses" / f"{seq}.txt"
    if pose_file.is_file():
        poses0 = kitti.read_poses_file(pose_file, expected=n)[list(keep)]
        T_cam0_from_cam = np.eye(4)
        T_cam0_from_cam[:3, 3] = -t_cam  # x_cam0 = x_cam - t
        out.poses = poses0 @ T_cam0_from_cam
    times = seq_dir / "times.txt"
    if times.is_file():
        out.timestamps = kitti.read_times_file(times, expected=n)[list(keep)]
    depth_dir = seq_dir / f"depth_{cam}"
    velo_dir = seq_dir / "velodyne"
    if depth_dir.is_dir():
        dpaths = [depth_dir / (p.stem + ".png") for p in files]
        out.depth_loader = lambda i: read_depth_png(dpaths[i])
    elif velo_dir.is_dir() and "Tr" in calib and calib["Tr"] is not None and calib["Tr"].size == 12:
        T = np.eye(4)
        T[:3, :] = calib["Tr"].reshape(3, 4)
        P = out.extra["P"]
        w, h = out.image_size

        def velo_depth(i, files=files, T=T, P=P):
            pts = kitti.read_velodyne(velo_dir / (files[i].stem + ".bin"))
            return kitti.project_points_to_depth(kitti.velodyne_to_rect_cam0(pts, T), P, w, h)

        out.depth_loader = velo_depth
    return out


_RAW_DRIVE = re.compile(r"^(\d{4}_\d{2}_\d{2})_drive_\d{4}_sync$")


def load_raw_sequence(ds: dict, dataset: str, drive: str) -> Sequence:
    """KITTI raw layout: one drive is one sequence."""
    m = _RAW_DRIVE.match(drive)
    if not m:
        raise DataError(drive, "KITTI raw drive names look like 2011_09_26_drive_0001_sync")
    root = Path(ds["root"])
    date_dir = root / m.group(1)
    drive_dir = date_dir / drive
    if not drive_dir.is_dir():
        raise DataError(drive_dir, "drive folder not found")
    cam = _camera_index(ds["camera"])
    stereo = ds.get("stereo_camera")
    req = {f"P_rect_0{cam}": 12, "R_rect_00": 9}
    if stereo:
        req[f"P_rect_0{_camera_index(stereo)}"] = 12
    c2c = kitti.read_calib_file(date_dir / "calib_cam_to_cam.txt", req)
    P = c2c[f"P_rect_0{cam}"].reshape(3, 4)
    K, t_cam = kitti.split_projection(P, f"{date_dir / 'calib_cam_to_cam.txt'}: P_rect_0{cam}")
    img_dir = drive_dir / ds["camera"] / "data"
    files_all = _list_images(img_dir)
    _check_consecutive(img_dir, files_all)
    n = len(files_all)
    keep = _frame_range(ds, n, img_dir)
    files = [files_all[i] for i in keep]
    out = Sequence(dataset, drive, "kitti_raw", [p.stem for p in files], files, K, _image_size(files[0]))
    out.extra["P"] = P
    if "static" in ds.get("split_files", {}):
        out.extra["static_frames"] = parse_static_frames(ds["split_files"]["static"]).get(drive, set())
    if stereo:
        sdir = drive_dir / stereo / "data"
        spaths = [sdir / p.name for p in files]
        missing = [p for p in spaths if not p.is_file()]
        if missing:
            raise DataError(missing[0], "stereo image missing for this frame")
        key = f"P_rect_0{_camera_index(stereo)}"
        _, t_st = kitti.split_projection(c2c[key], f"{date_dir / 'calib_cam_to_cam.txt'}: {key}")
        out.stereo_paths = spaths
        out.baseline = float(t_cam[0] - t_st[0])
    ts = drive_dir / ds["camera"] / "timestamps.txt"
    if ts.is_file():
        t = kitti.read_raw_timestamps(ts)
        if len(t) != n:
            raise DataError(ts, f"{len(t)} timestamps for {n} frames")
        out.timestamps = t[list(keep)]
    v2c_path = date_dir / "calib_velo_to_cam.txt"
    if v2c_path.is_file():
        v2c = kitti.read_calib_file(v2c_path, {"R": 9, "T": 3})
        T_cam0_velo = kitti.rigid_from_calib(v2c["R"], v2c["T"])
        R_rect = c2c["R_rect_00"].reshape(3, 3)
        out.extra["T_cam0_velo"] = T_cam0_velo
        velo_dir = drive_dir / "velodyne_points" / "data"
        w, h = out.image_size
        if velo_dir.is_dir():

            def velo_depth(i, files=files):
                return raw_velodyne_depth(velo_dir / (files[i].stem + ".bin"), T_cam0_velo, R_rect, P, (w, h))

            out.depth_loader = velo_depth
        i2v_path = date_dir / "calib_imu_to_velo.txt"
        oxts_dir = drive_dir / "oxts" / "data"
        if i2v_path.is_file() and oxts_dir.is_dir():
            i2v = kitti.read_calib_file(i2v_path, {"R": 9, "T": 3})
            oxts_files = sorted(oxts_dir.glob("*.txt"))
            if len(oxts_files) != n:
                raise DataError(oxts_dir, f"{len(oxts_files)} OXTS files for {n} frames")
            rows = [kitti.read_oxts_file(p) for p in oxts_files]
            T_w_imu = kitti.oxts_to_imu_poses(np.array(rows))
            T_rect = np.eye(4)
            T_rect[:3, :3] = R_rect
            T_off = np.eye(4)
            T_off[:3, 3] = t_cam
            T_cam_imu = T_off @ T_rect @ T_cam0_velo @ kitti.rigid_from_calib(i2v["R"], i2v["T"])
            poses = T_w_imu @ np.linalg.inv(T_cam_imu)
            poses = np.linalg.inv(poses[0]) @ poses  # world = first camera
            out.poses = poses[list(keep)]
    return out


def raw_velodyne_depth(velo_path, T_cam0_velo, R_rect, P, size) -> np.ndarray:
    """Ground-truth depth (H, W) of a KITTI raw image from its velodyne scan, as the published tables compute it:
    points in front of the scanner (x >= 0), through R_rect @ T_cam0_velo into the rectified frame, projected
    by the camera's P_rect onto pixel round(projection) - 1, the nearest point kept per pixel."""
    pts = kitti.read_velodyne(velo_path)
    pts = pts[pts[:, 0] >= 0]
    cam = kitti.velodyne_to_rect_cam0(pts, T_cam0_velo, R_rect)
    return kitti.project_points_to_depth(cam, P, size[0], size[1], pixel_offset=kitti.KITTI_PIXEL_OFFSET)


def parse_static_frames(path) -> dict[str, set[str]]:
    """SfMLearner's static-frame list (``DATE DRIVE FRAME`` lines) -> {drive: {frame id}}."""
    path = Path(path)
    if not path.is_file():
        raise DataError(path, "static-frame list not found")
    out: dict[str, set[str]] = {}
    for lineno, line in enumerate(kitti.read_text_lines(path), 1):
        parts = line.split()
        if not parts:
            continue
        if len(parts) != 3 or not _RAW_DRIVE.match(parts[1]) or not parts[2].isdigit():
            raise DataError(path, f"line {lineno}: expected 'DATE DRIVE FRAME', got {line[:60]!r}")
        out.setdefault(parts[1], set()).add(f"{int(parts[2]):010d}")
    return out


def parse_split_file(path) -> list[tuple[str, str, str]]:
    """Eigen-style split list -> [(drive, frame id, camera)].

    Accepts SfMLearner lines (``2011_09_26/2011_09_26_drive_0002_sync/image_02/data/0000000069.png``) and
    monodepth2 lines (``2011_09_26/2011_09_26_drive_0002_sync 69 l``; l = image_02, r = image_03).
    """
    path = Path(path)
    if not path.is_file():
        raise DataError(path, "split file not found")
    out = []
    for lineno, line in enumerate(kitti.read_text_lines(path), 1):
        line = line.strip()
        if not line:
            continue
        parts = line.split()
        if len(parts) == 1:
            bits = parts[0].split("/")
            if len(bits) < 5 or bits[-2] != "data":
                raise DataError(path, f"line {lineno}: expected DATE/DRIVE/image_0N/data/FRAME.png, got {line[:60]!r}")
            out.append((bits[1], Path(bits[-1]).stem, bits[2]))
        elif len(parts) == 3 and parts[1].isdigit() and parts[2] in ("l", "r"):
            out.append(
                (parts[0].split("/")[-1], f"{int(parts[1]):010d}", "image_02" if parts[2] == "l" else "image_03")
            )
        else:
            raise DataError(path, f"line {lineno}: not an SfMLearner or monodepth2 split line: {line[:60]!r}")
    return out


def segment_source(ds: dict, name: str) -> tuple[str, tuple[int, int] | None]:
    """The sequence folder a (segment or sequence) name reads and its [start, stop) frames, None for all."""
    seg = (ds.get("segments") or {}).get(name)
    return (name, None) if seg is None else (seg["sequence"], tuple(seg["frames"]))


def load_sequence(ds: dict, dataset: str, seq: str) -> Sequence:
    """Load one sequence of a (validated, resolved) manifest dataset entry; a segment (``segments``) is its
    sequence's frame range, named by the segment."""
    source, frames = segment_source(ds, seq)
    if frames is not None:
        out = load_sequence(dict(ds, frames=list(frames), segments={}), dataset, source)
        out.name = seq
        return out
    fmt = ds["format"]
    if fmt in ("kitti_odometry", "synthetic"):
        return load_odometry_sequence(ds, dataset, seq)
    if fmt == "kitti_raw":
        return load_raw_sequence(ds, dataset, seq)
    if fmt == "image_folder":
        from preprocess.data.image_folder import load_image_folder_sequence

        return load_image_folder_sequence(ds, dataset, seq)
    raise DataError(dataset, f"unknown format {fmt!r}")


def resolve_dataset(manifest_path, dataset: str) -> dict:
    """The (validated, resolved) manifest entry of ``dataset``; an unknown one is a DataError naming the manifest."""
    from preprocess.data.manifest import load_manifest

    manifest = load_manifest(manifest_path)
    if dataset not in manifest["datasets"]:
        raise DataError(
            manifest_path, f"no dataset {dataset!r} in the manifest (it has: {', '.join(sorted(manifest['datasets']))})"
        )
    return manifest["datasets"][dataset]


def resolve_sequence(manifest_path, dataset: str, sequence: str) -> tuple[dict, Sequence]:
    """The manifest entry of ``dataset`` and its loaded ``sequence``: the one way a stage goes from the manifest
    to a sequence. An unknown dataset or sequence is a DataError naming the manifest."""
    ds = resolve_dataset(manifest_path, dataset)
    if sequence not in ds["sequences"]:
        raise DataError(
            manifest_path, f"datasets.{dataset}: no sequence {sequence!r} (it has: {', '.join(ds['sequences'])})"
        )
    return ds, load_sequence(ds, dataset, sequence)
