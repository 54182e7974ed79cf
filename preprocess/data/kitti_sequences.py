"""KITTI's two layouts as ``Sequence`` records: odometry (also the embedded synthetic set's) and raw drives.

- kitti_odometry / synthetic: ``ROOT/sequences/SS/image_N/NNNNNN.png``, ``ROOT/sequences/SS/calib.txt``
  (P0..P3, optional Tr), optional ``times.txt``, optional ``ROOT/poses/SS.txt``, optional depth as KITTI depth
  PNGs (uint16, metres x 256) in ``ROOT/sequences/SS/depth_N/`` or velodyne scans in ``velodyne/``.
- kitti_raw: ``ROOT/DATE/DATE_drive_XXXX_sync/image_0N/data/*.png``, ``ROOT/DATE/calib_cam_to_cam.txt``,
  ``calib_velo_to_cam.txt`` (+ ``calib_imu_to_velo.txt`` and ``oxts/data`` for poses), ``velodyne_points/data``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from preprocess.data import kitti
from preprocess.data.sequence import (
    Sequence,
    camera_index,
    check_consecutive,
    frame_range,
    image_size,
    list_images,
    read_depth_png,
    stereo_partner,
)
from preprocess.data.splits import parse_static_frames
from preprocess.utils.errors import DataError


def load_odometry_sequence(ds: dict, dataset: str, seq: str) -> Sequence:
    """KITTI odometry layout (also the synthetic set's)."""
    root = Path(ds["root"])
    seq_dir = root / "sequences" / seq
    if not seq_dir.is_dir():
        raise DataError(seq_dir, "sequence folder not found")
    cam = camera_index(ds["camera"])
    stereo = ds.get("stereo_camera")
    required = {f"P{cam}": 12}
    if stereo:
        required[f"P{camera_index(stereo)}"] = 12
    calib = kitti.read_calib_file(seq_dir / "calib.txt", required)
    K, t_cam = kitti.split_projection(calib[f"P{cam}"], f"{seq_dir / 'calib.txt'}: P{cam}")
    files_all = list_images(seq_dir / ds["camera"])
    check_consecutive(seq_dir / ds["camera"], files_all)
    n = len(files_all)
    keep = frame_range(ds, n, seq_dir / ds["camera"])
    files = [files_all[i] for i in keep]
    out = Sequence(dataset, seq, ds["format"], [p.stem for p in files], files, K, image_size(files[0]))
    out.extra["P"] = calib[f"P{cam}"].reshape(3, 4)
    if stereo:
        key = f"P{camera_index(stereo)}"
        _, t_st = kitti.split_projection(calib[key], f"{seq_dir / 'calib.txt'}: {key}")
        stereo_partner(out, seq_dir / stereo, t_cam, t_st, seq_dir / "calib.txt", (ds["camera"], stereo))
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


def load_raw_sequence(ds: dict, dataset: str, drive: str) -> Sequence:
    """KITTI raw layout: one drive is one sequence."""
    m = kitti.RAW_DRIVE.match(drive)
    if not m:
        raise DataError(drive, "KITTI raw drive names look like 2011_09_26_drive_0001_sync")
    root = Path(ds["root"])
    date_dir = root / m.group(1)
    drive_dir = date_dir / drive
    if not drive_dir.is_dir():
        raise DataError(drive_dir, "drive folder not found")
    cam = camera_index(ds["camera"])
    stereo = ds.get("stereo_camera")
    req = {f"P_rect_0{cam}": 12, "R_rect_00": 9}
    if stereo:
        req[f"P_rect_0{camera_index(stereo)}"] = 12
    c2c = kitti.read_calib_file(date_dir / "calib_cam_to_cam.txt", req)
    P = c2c[f"P_rect_0{cam}"].reshape(3, 4)
    K, t_cam = kitti.split_projection(P, f"{date_dir / 'calib_cam_to_cam.txt'}: P_rect_0{cam}")
    img_dir = drive_dir / ds["camera"] / "data"
    files_all = list_images(img_dir)
    check_consecutive(img_dir, files_all)
    n = len(files_all)
    keep = frame_range(ds, n, img_dir)
    files = [files_all[i] for i in keep]
    out = Sequence(dataset, drive, "kitti_raw", [p.stem for p in files], files, K, image_size(files[0]))
    out.extra["P"] = P
    if "static" in ds.get("split_files", {}):
        out.extra["static_frames"] = parse_static_frames(ds["split_files"]["static"]).get(drive, set())
    if stereo:
        key = f"P_rect_0{camera_index(stereo)}"
        calib = date_dir / "calib_cam_to_cam.txt"
        _, t_st = kitti.split_projection(c2c[key], f"{calib}: {key}")
        stereo_partner(out, drive_dir / stereo / "data", t_cam, t_st, calib, (ds["camera"], stereo))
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
