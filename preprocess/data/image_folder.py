"""``format: image_folder``: any calibrated monocular video, one folder of images per sequence.

Layout: ``ROOT/SEQ/*.png`` or ``*.jpg`` (frames in file-name order, frame ids = file stems), colour or grayscale;
K from the manifest's ``intrinsics`` (pixels of the images as stored); optional ground truth
``ROOT/SEQ/<poses>``: camera-to-world, one line per image in file order, KITTI (12 numbers) or TUM (8 columns,
``t tx ty tz qx qy qz qw``; the time stamps become the sequence's).

With ``distortion`` (OpenCV coefficients), the sequence is the *undistorted* one: its K is OpenCV's optimal new
camera matrix with no black border (``alpha = 0``, same image size), and its images are the undistorted copies in
``ROOT/SEQ/undistorted_<hash>/`` (PNG, the hash names K, the coefficients and the size), written once by
``undistort_sequence`` (the workflow's data stage, ``validate``) and read by every later stage.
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
from preprocess.data.datasets import IMAGE_EXTS, Sequence, _frame_range, _image_size, read_image
from preprocess.data.tum import read_tum
from preprocess.utils.errors import DataError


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
    if not folder.is_dir():
        raise DataError(folder, "sequence folder not found")
    files = sorted(p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_EXTS)
    if not files:
        raise DataError(folder, "no images (.png/.jpg) in the sequence folder")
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
    first = next((ln for ln in path.read_text().splitlines() if ln.strip() and not ln.startswith("#")), "")
    cols = len(first.replace(",", " ").split())
    if cols == 12:
        return kitti.read_poses_file(path, expected=expected), None
    if cols == 8:
        stamps, poses = read_tum(path)
        if len(poses) != expected:
            raise DataError(path, f"{len(poses)} poses for {expected} images: one line per image, in file order")
        return poses, stamps
    raise DataError(path, f"first pose line has {cols} columns: expected 12 (KITTI) or 8 (TUM t tx ty tz qx qy qz qw)")


def undistortion_folder(seq_dir: Path, K: np.ndarray, dist, size) -> Path:
    key = json.dumps(dict(K=np.round(K, 9).tolist(), dist=[float(d) for d in dist], size=list(size)))
    return seq_dir / f"undistorted_{hashlib.sha256(key.encode()).hexdigest()[:10]}"


def load_image_folder_sequence(ds: dict, dataset: str, seq: str) -> Sequence:
    seq_dir = Path(ds["root"]) / seq
    files_all = _list_frames(seq_dir)
    n = len(files_all)
    keep = _frame_range(ds, n, seq_dir)
    files = [files_all[i] for i in keep]
    size = _image_size(files[0])
    K = intrinsics_matrix(ds["intrinsics"])
    out = Sequence(dataset, seq, "image_folder", [p.stem for p in files], files, K, size)
    if ds.get("distortion"):
        dist = np.asarray(ds["distortion"], np.float64)
        newK = undistorted_camera(K, dist, size)
        folder = undistortion_folder(seq_dir, K, dist, size)
        out.extra["undistortion"] = dict(source_paths=files, K=K, dist=dist, folder=folder)
        out.K = newK
        out.image_paths = [folder / (p.stem + ".png") for p in files]
    if ds.get("poses"):
        poses, stamps = read_pose_lines(seq_dir / ds["poses"], n)
        out.poses = poses[list(keep)]
        if stamps is not None:
            out.timestamps = stamps[list(keep)]
    return out


def undistort_sequence(seq: Sequence, log=None) -> int:
    """Write the undistorted images of ``seq`` (when it has a distortion model and they are not there yet) into
    their folder, atomically (a temporary folder renamed when complete). Returns the number of images written."""
    from tqdm import tqdm

    und = seq.extra.get("undistortion")
    if und is None:
        return 0
    folder: Path = und["folder"]
    missing = [p for p in seq.image_paths if not p.is_file()]
    if not missing:
        return 0
    w, h = seq.image_size
    maps = undistortion_maps(und["K"], und["dist"], seq.K, (w, h))
    tmp = folder.with_name(folder.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    if folder.is_dir():  # keep the frames already written (another frame range of the same sequence)
        for p in folder.iterdir():
            shutil.copy2(p, tmp / p.name)
    todo = [(s, d) for s, d in zip(und["source_paths"], seq.image_paths) if not d.is_file()]
    for src, dst in tqdm(todo, desc=f"undistort {seq.name}", disable=None, mininterval=2.0):
        img = read_image(src)
        if (img.shape[1], img.shape[0]) != (w, h):
            raise DataError(src, f"image is {img.shape[1]}x{img.shape[0]}, the sequence's first frame is {w}x{h}")
        if not cv2.imwrite(str(tmp / dst.name), undistort_image(img, maps)):
            raise DataError(tmp / dst.name, "could not write the undistorted image")
    if folder.is_dir():
        shutil.rmtree(folder)
    os.replace(tmp, folder)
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
