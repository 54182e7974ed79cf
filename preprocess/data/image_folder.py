"""``format: image_folder``: any calibrated monocular video, one folder of images per sequence.

Layout: ``ROOT/SEQ/*.png`` or ``*.jpg`` (frame ids = file stems, any UTF-8 name; frames in ``h5io.frame_order``:
all-digit names numerically, then the others in string order), colour or grayscale (every frame like the first);
K from the manifest's ``intrinsics`` (pixels of the images as stored); optional ground truth
``ROOT/SEQ/<poses>``: camera-to-world, one line per image in frame order, KITTI (12 numbers) or TUM (8 columns,
``t tx ty tz qx qy qz qw``; the time stamps become the sequence's).

The dataset folder is only read (a symlinked sequence folder too): nothing is ever written inside ROOT.

With ``distortion`` (OpenCV coefficients), the sequence is the *undistorted* one: its K is OpenCV's optimal new
camera matrix with no black border (``alpha = 0``, same image size), and its images are the undistorted copies in
``resources/undistorted/<dataset>/<sequence>/<hash>/`` of the working folder (the workflow's, the repository; PNG,
the hash names K, the coefficients and the size), written by ``undistort_sequence`` (the workflow's data stage,
``validate``) and read by every later stage. The folder's ``sources.json`` records each copy's source (file name,
bytes, mtime_ns): a changed source frame is undistorted again.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from pathlib import Path

import cv2
import numpy as np

from preprocess.data import kitti
from preprocess.data.sequence import (
    IMAGE_EXTS,
    Sequence,
    check_frame,
    file_stamp,
    frame_range,
    image_channels,
    image_size,
    read_image,
)
from preprocess.data.tum import read_tum
from preprocess.utils.errors import DataError, describe_os_error
from preprocess.utils.outputs import check_output_path, make_parent, remove_quietly, temporary_path

# where the undistorted frames go, relative to the working folder: resources/undistorted/<dataset>/<sequence>/<hash>
UNDISTORTED_FOLDER = Path("resources") / "undistorted"
SOURCES_FILE = "sources.json"


def intrinsics_matrix(intr: dict) -> np.ndarray:
    return np.array([[intr["fx"], 0.0, intr["cx"]], [0.0, intr["fy"], intr["cy"]], [0.0, 0.0, 1.0]])


def undistorted_camera(K: np.ndarray, dist, size: tuple[int, int]) -> np.ndarray:
    """OpenCV's optimal new K for the undistorted images of ``size`` (w, h): every pixel valid (alpha 0)."""
    newK, _ = cv2.getOptimalNewCameraMatrix(K, np.asarray(dist, np.float64), size, 0.0, size)
    return newK


def undistortion_maps(K: np.ndarray, dist, newK: np.ndarray, size: tuple[int, int]):
    """OpenCV's pixel maps from the undistorted image (camera ``newK``, ``size`` (w, h)) into the distorted one."""
    return cv2.initUndistortRectifyMap(K, np.asarray(dist, np.float64), None, newK, size, cv2.CV_32FC1)


def undistort_image(img: np.ndarray, maps) -> np.ndarray:
    """One image undistorted with ``undistortion_maps`` (bilinear; edge pixels replicated)."""
    return cv2.remap(img, *maps, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)


def _list_frames(folder: Path) -> list[Path]:
    """The image files of a sequence folder in frame order; a name that cannot be a frame id (not UTF-8, ``.``)
    or two images of one stem are a DataError."""
    from preprocess.utils.h5io import frame_order

    if not folder.is_dir():
        raise DataError(folder, "sequence folder not found")
    files = [p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_EXTS]
    if not files:
        raise DataError(folder, "no images (.png/.jpg) in the sequence folder")
    for p in files:
        try:
            p.name.encode("utf-8")
        except UnicodeEncodeError:
            raise DataError(p, "file name is not valid UTF-8: rename the frame (frame ids are file names)") from None
        if p.stem == ".":
            raise DataError(p, "frame id '.' (the file name without extension) cannot name a frame: rename it")
    files.sort(key=lambda p: (frame_order(p.stem), p.name))
    stems = [p.stem for p in files]
    if len(set(stems)) != len(stems):
        dup = next(s for s in stems if stems.count(s) > 1)
        raise DataError(folder, f"two images share the name {dup!r} (frame ids are file names without extension)")
    return files


def read_pose_lines(path: Path, expected: int) -> tuple[np.ndarray, np.ndarray | None]:
    """Camera-to-world poses (N, 4, 4) of a KITTI (12 numbers per line) or TUM (8 columns) file, and the TUM time
    stamps (None for KITTI). The line count must equal the image count."""
    if not path.is_file():
        raise DataError(path, "poses file not found")
    first = next((ln for ln in kitti.read_text_lines(path) if ln.strip() and not ln.startswith("#")), "")
    cols = len(first.replace(",", " ").split())
    if cols == 12:
        return kitti.read_poses_file(path, expected=expected), None
    if cols == 8:
        stamps, poses = read_tum(path)
        if len(poses) != expected:
            raise DataError(path, f"{len(poses)} poses for {expected} images: one line per image, in frame order")
        return poses, stamps
    raise DataError(path, f"first pose line has {cols} columns: expected 12 (KITTI) or 8 (TUM t tx ty tz qx qy qz qw)")


def lens_hash(K: np.ndarray, dist, size) -> str:
    """10 hex digits naming K (pixels), the distortion coefficients and the image size (width, height)."""
    key = json.dumps(dict(K=np.round(K, 9).tolist(), dist=[float(d) for d in dist], size=list(size)))
    return hashlib.sha256(key.encode()).hexdigest()[:10]


def undistortion_folder(dataset: str, sequence: str, K: np.ndarray, dist, size, base=None) -> Path:
    """The folder of a sequence's undistorted frames: ``base`` (default the working folder) /
    ``resources/undistorted/<dataset>/<sequence>/<lens hash>``, absolute; never inside the dataset."""
    return Path(base or Path.cwd()).absolute() / UNDISTORTED_FOLDER / dataset / sequence / lens_hash(K, dist, size)


def load_image_folder_sequence(ds: dict, dataset: str, seq: str) -> Sequence:
    seq_dir = Path(ds["root"]) / seq
    files_all = _list_frames(seq_dir)
    n = len(files_all)
    keep = frame_range(ds, n, seq_dir)
    files = [files_all[i] for i in keep]
    size = image_size(files[0])
    K = intrinsics_matrix(ds["intrinsics"])
    out = Sequence(dataset, seq, "image_folder", [p.stem for p in files], files, K, size)
    if ds.get("distortion"):
        dist = np.asarray(ds["distortion"], np.float64)
        newK = undistorted_camera(K, dist, size)
        folder = undistortion_folder(dataset, seq, K, dist, size)
        out.extra["undistortion"] = dict(source_paths=files, K=K, dist=dist, folder=folder)
        out.K = newK
        out.image_paths = [folder / (p.stem + ".png") for p in files]
    if ds.get("poses"):
        poses, stamps = read_pose_lines(seq_dir / ds["poses"], n)
        out.poses = poses[list(keep)]
        if stamps is not None:
            out.timestamps = stamps[list(keep)]
    return out


def _read_sources(folder: Path) -> dict:
    """{copy's file name: source stamp} of an undistortion folder; {} where there is none or it is unreadable."""
    try:
        record = json.loads((folder / SOURCES_FILE).read_text(encoding="utf-8"))
        return {str(k): list(v) for k, v in record["frames"].items()}
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return {}


def undistort_sequence(seq: Sequence, log=None) -> int:
    """Write the undistorted images of ``seq`` (when it has a distortion model) that are missing or whose source
    frame changed (name, bytes, mtime_ns) into their folder (``undistortion_folder``), as a whole: a temporary
    folder beside it (``outputs.temporary_path``) with the still-current copies and the new ones, renamed onto
    it when complete and removed on any error. Every source must have the first frame's size and channels.
    Returns the number of images written."""
    from tqdm import tqdm

    und = seq.extra.get("undistortion")
    if und is None:
        return 0
    folder: Path = und["folder"]
    record = _read_sources(folder)
    stamps = {dst.name: file_stamp(src) for src, dst in zip(und["source_paths"], seq.image_paths)}
    todo = [
        (src, dst)
        for src, dst in zip(und["source_paths"], seq.image_paths)
        if record.get(dst.name) != stamps[dst.name] or not dst.is_file()
    ]
    if not todo:
        return 0
    check_output_path(folder)  # inside resources/ of the working folder, whatever links lie on the way
    w, h = seq.image_size
    first_channels = image_channels(read_image(und["source_paths"][0]))
    maps = undistortion_maps(und["K"], und["dist"], seq.K, (w, h))
    make_parent(folder)
    tmp, old = temporary_path(folder), None
    try:
        tmp.mkdir()
        written = {d.name for _, d in todo}
        kept = {}
        for name, stamp in record.items():  # current copies of other frames (another frame range) stay
            if name not in written and (folder / name).is_file():
                try:
                    os.link(folder / name, tmp / name)
                except OSError:
                    shutil.copy2(folder / name, tmp / name)
                kept[name] = stamp
        for src, dst in tqdm(todo, desc=f"undistort {seq.name}", disable=None, mininterval=2.0):
            img = read_image(src)
            check_frame(src, img, (w, h), first_channels)
            if not cv2.imwrite(str(tmp / dst.name), undistort_image(img, maps)):
                raise DataError(folder / dst.name, "could not write the undistorted image")
            kept[dst.name] = stamps[dst.name]
        (tmp / SOURCES_FILE).write_text(json.dumps({"frames": dict(sorted(kept.items()))}, indent=1) + "\n")
        if folder.exists() or folder.is_symlink():
            old = temporary_path(folder)
            os.replace(folder, old)
        os.replace(tmp, folder)
    except OSError as err:
        remove_quietly(tmp)
        if old is not None and not folder.exists():
            os.replace(old, folder)
        raise DataError(folder, f"cannot write the undistorted frames: {describe_os_error(err)}") from None
    except BaseException:
        remove_quietly(tmp)
        if old is not None and not folder.exists():
            os.replace(old, folder)
        raise
    if old is not None:
        remove_quietly(old)
    if log:
        log.info(
            "%s/%s: %d frames undistorted into %s (new K fx %.2f fy %.2f cx %.2f cy %.2f)",
            seq.dataset,
            seq.name,
            len(todo),
            folder,
            seq.K[0, 0],
            seq.K[1, 1],
            seq.K[0, 2],
            seq.K[1, 2],
        )
    return len(todo)
