"""Helpers shared by the tests (imported as ``from helpers import ...``): small KITTI odometry folders written on
the fly, a tiny embedded sequence run through the stages, and the marker of the tests that need the real KITTI
sample."""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np
import pytest

REPO = Path(__file__).resolve().parent.parent
KITTI_SAMPLE = Path(os.environ.get("KITTI_SAMPLE", REPO.parent / "shared" / "data" / "kitti_odometry_07_first160"))

needs_kitti_sample = pytest.mark.skipif(
    not KITTI_SAMPLE.is_dir(), reason=f"real KITTI sample not present ({KITTI_SAMPLE})"
)

K_TEST = np.array([[700.0, 0.0, 300.5], [0.0, 700.0, 90.25], [0.0, 0.0, 1.0]])


def write_image(path, w=64, h=32, color=False, seed=0):
    rng = np.random.default_rng(seed)
    img = rng.integers(0, 255, (h, w, 3) if color else (h, w), dtype=np.uint8)
    path.parent.mkdir(parents=True, exist_ok=True)
    assert cv2.imwrite(str(path), img)


def p_line(name, K, tx=0.0):
    P = np.hstack([K, K @ np.array([[tx], [0.0], [0.0]])])
    return f"{name}: " + " ".join(f"{v:.12e}" for v in P.reshape(-1))


def make_odometry(root: Path, seq="00", n=5, cameras=("image_0", "image_1"), poses=True, color=False):
    """A KITTI odometry folder: P0/P1 (baseline 0.5 m), P2/P3 offset by 0.06 m, n frames per camera."""
    sd = root / "sequences" / seq
    for cam in cameras:
        for t in range(n):
            write_image(sd / cam / f"{t:06d}.png", color=color, seed=t)
    lines = [
        p_line("P0", K_TEST),
        p_line("P1", K_TEST, -0.5),
        p_line("P2", K_TEST, 0.06),
        p_line("P3", K_TEST, -0.47),
        "Tr: " + " ".join(["1 0 0 0 0 1 0 0 0 0 1 0"]),
    ]
    (sd / "calib.txt").write_text("\n".join(lines) + "\n")
    np.savetxt(sd / "times.txt", np.arange(n) * 0.1)
    if poses:
        (root / "poses").mkdir(parents=True, exist_ok=True)
        rows = []
        for t in range(n):
            T = np.eye(4)[:3]
            T = T.copy()
            T[2, 3] = 0.8 * t
            rows.append(" ".join(f"{v:.6e}" for v in T.reshape(-1)))
        (root / "poses" / f"{seq}.txt").write_text("\n".join(rows) + "\n")
    return root


def odom_entry(root, **kw):
    d = dict(format="kitti_odometry", root=str(root), sequences=["00"], camera="image_0", splits={"train": ["00"]})
    d.update(kw)
    return d


def image_folder_entry(root, intrinsics: dict, **kw):
    """A manifest entry of an image_folder dataset with one sequence run1 and its poses.txt, training on it."""
    d = dict(
        format="image_folder",
        root=str(root),
        sequences=["run1"],
        intrinsics=intrinsics,
        poses="poses.txt",
        splits={"train": ["run1"]},
    )
    d.update(kw)
    return d


def synthetic_pipeline(root: Path, conf: dict, until: str = "cache", cache_conf: dict | None = None):
    """Render one embedded sequence "00" under root/data and run the stages up to ``until`` (matches, weak,
    cache) with the default settings. Files: features.h5, features_stereo.h5, matches.h5, w.h5, w.txt,
    train_cache.h5 in root; returns (root, manifest path)."""
    from preprocess.data import synthetic
    from preprocess.stages import build_cache, features, match_pairs, weak_poses

    synthetic.generate_sequence(root / "data", "00", conf)
    man = synthetic.write_manifest(root / "m.yaml", root / "data")
    features.main({}, man, "s", "00", root / "features.h5")
    features.main({}, man, "s", "00", root / "features_stereo.h5", stereo=True)
    match_pairs.main({}, root / "features.h5", root / "matches.h5")
    if until in ("weak", "cache"):
        weak_poses.main(
            {},
            man,
            "s",
            "00",
            root / "features.h5",
            root / "matches.h5",
            root / "w.h5",
            root / "w.txt",
            stereo_h5=root / "features_stereo.h5",
        )
    if until == "cache":
        build_cache.main(
            cache_conf or {},
            man,
            "s",
            "00",
            root / "features.h5",
            root / "matches.h5",
            root / "w.h5",
            root / "train_cache.h5",
        )
    return root, man


def small_opts(cache, out, **kw):
    """Options of a short CPU training on ``cache`` (ResNet-18, batch 2, 6 steps, lr 1e-3), ``kw`` overriding them."""
    from train.options import Options

    base = Options(variant=kw.pop("variant", "pairwise_matching")).apply_variant().to_dict()
    base.update(
        train_caches=[str(cache)],
        num_layers=18,
        batch_size=2,
        max_steps=6,
        log_every=1,
        val_every=0,
        checkpoint_every=3,
        threads=2,
        out_dir=str(out),
        learning_rate=1e-3,
    )
    base.update(kw)
    return Options.from_dict(base)


# velodyne -> camera rotation of the KITTI rigs (x forward, y left, z up -> x right, y down, z forward)
R_CAM_VELO = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
T_CAM_VELO = np.array([0.02, -0.08, -0.27])


RAW_TRAIN_DRIVE, RAW_TEST_DRIVE = "2011_09_26_drive_0001_sync", "2011_09_26_drive_0002_sync"


def raw_entry(**kw):
    """A kitti_raw manifest entry for a ``make_raw_from_synthetic`` folder ``raw`` with the two drives, the test
    drive's images listed in ``test.txt``; ``kw`` overriding keys."""
    d = dict(
        format="kitti_raw",
        root="raw",
        sequences=[RAW_TRAIN_DRIVE, RAW_TEST_DRIVE],
        camera="image_02",
        stereo_camera="image_03",
        splits={},
        split_files={"test": "test.txt"},
    )
    d.update(kw)
    return d


def make_raw_from_synthetic(root: Path, drives: dict[str, int], conf: dict, step: int = 3) -> Path:
    """A KITTI raw folder (date 2011_09_26) whose drives are embedded sequences rendered with ``conf`` and the
    seed given per drive: image_02 / image_03 (baseline 0.54 m), calib_cam_to_cam.txt (R_rect_00 = I),
    calib_velo_to_cam.txt (``R_CAM_VELO``, ``T_CAM_VELO``) and a velodyne scan per frame made of the rendered
    depth of every ``step``-th pixel, back-projected from that pixel's centre."""
    from preprocess.data import synthetic, synthetic_scene
    from preprocess.data.sequence import read_depth_png

    date = root / "2011_09_26"
    date.mkdir(parents=True, exist_ok=True)
    K = None
    for k, (drive, seed) in enumerate(drives.items()):
        render = root / "_render" / str(k)
        synthetic.generate_sequence(render, "00", dict(conf, seed=seed))
        sd = render / "sequences" / "00"
        K = synthetic_scene.intrinsics(conf["width"], conf["height"])
        vd = date / drive / "velodyne_points" / "data"
        vd.mkdir(parents=True)
        for src, cam in (("image_2", "image_02"), ("image_3", "image_03")):
            (date / drive / cam / "data").mkdir(parents=True)
            for p in sorted((sd / src).glob("*.png")):
                (date / drive / cam / "data" / f"{int(p.stem):010d}.png").write_bytes(p.read_bytes())
        for p in sorted((sd / "depth_2").glob("*.png")):
            depth = read_depth_png(p)
            v, u = np.mgrid[0 : depth.shape[0] : step, 0 : depth.shape[1] : step]
            z = depth[v, u]
            keep = z > 0
            u, v, z = u[keep], v[keep], z[keep].astype(np.float64)
            cam = np.linalg.solve(K, np.stack([u * z, v * z, z]))  # (3, N) in the camera (= rectified cam0)
            velo = R_CAM_VELO.T @ (cam - T_CAM_VELO[:, None])
            pts = np.c_[velo.T, np.full(len(z), 0.5)].astype(np.float32)
            pts.tofile(vd / f"{int(p.stem):010d}.bin")
    c2c = [
        p_line("P_rect_00", K),
        p_line("P_rect_02", K),
        p_line("P_rect_03", K, -0.54),
        "R_rect_00: 1 0 0 0 1 0 0 0 1",
    ]
    (date / "calib_cam_to_cam.txt").write_text("\n".join(c2c) + "\n")
    (date / "calib_velo_to_cam.txt").write_text(
        "R: " + " ".join(map(str, R_CAM_VELO.reshape(-1))) + "\nT: " + " ".join(map(str, T_CAM_VELO)) + "\n"
    )
    return root


def train_tiny_run(root: Path) -> Path:
    """Two training steps on a 6-frame embedded sequence cached at 64 x 208, in ``root``: returns ``root``, which
    holds train_cache.h5, data/sequences/00/image_2 (the frames) and run/ (weights.pt, checkpoint.pt)."""
    from train.trainer import train

    synthetic_pipeline(
        root,
        dict(seed=4, width=416, height=128, num_frames=6, moving_objects=False),
        cache_conf=dict(height=64, width=208),
    )
    opts = small_opts(root / "train_cache.h5", root / "run", max_steps=2, checkpoint_every=2, learning_rate=1e-4)
    train(opts, log=lambda m: None)
    return root


# CLI modules whose entry point is not main() (there main() is the library function)
CLI_ENTRY = {"train.evaluation.evaluate_depth_split": "cli"}


def call_cli(module: str, argv, capsys) -> tuple[int, str]:
    """Run a CLI's entry point in this process: its exit status and its stderr."""
    import importlib

    entry = getattr(importlib.import_module(module), CLI_ENTRY.get(module, "main"))
    capsys.readouterr()
    try:
        entry([str(a) for a in argv])
        code = 0
    except SystemExit as e:
        code = e.code
    return code, capsys.readouterr().err
