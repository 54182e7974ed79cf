"""The embedded default dataset: KITTI-like driving sequences rendered by ray casting, with ground truth.

A sequence is a car-like camera path (mostly forward, about ``speed`` metres per frame, with turns) along a
textured road lined with building facades, parked cars and poles (occluders) and optional moving cars.
Every surface is a planar rectangle with a procedural texture defined on the surface (or on the ground
plane), so the same 3D point has the same colour in every frame unless a nuisance says otherwise.
Texture octaves finer than the pixel footprint are faded out (anti-aliasing, like mip-mapping).

Nuisances that break the photometric assumption, each a manifest switch: per-frame exposure gain,
vignetting, view-dependent specular highlights (car bodies, windows), moving objects, occlusions (parked
cars and poles). Sensor noise is ``noise_std``.

Output, in the KITTI odometry layout under ``ROOT``:
``sequences/SS/image_2`` (left colour), ``image_3`` (right colour, baseline 0.54 m), ``depth_2`` (KITTI depth
PNG: uint16, metres x 256, 0 = sky/no depth), ``calib.txt`` (P0..P3; cam0 = cam2), ``times.txt`` (10 Hz)
and ``poses/SS.txt`` (camera-to-world of cam0/cam2, world = first camera).
Frames: camera x right, y down, z forward (KITTI/OpenCV).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
from pathlib import Path

import cv2
import numpy as np

from preprocess.data.kitti import write_poses_file
from preprocess.data.sequence import write_depth_png
from preprocess.data.synthetic_render import rect_bounds, render, to_uint8, vignette
from preprocess.data.synthetic_scene import BASELINE, intrinsics, make_scene, mover_rects, sequence_path, sequence_seed
from preprocess.utils.conf import parse_conf_json
from preprocess.utils.errors import DataError, cli_entry, get_logger
from preprocess.utils.outputs import (
    atomic_output,
    check_output_paths,
    remove_quietly,
    temporary_path,
    write_text_atomic,
)


# ---------------------------------------------------------------------------------------------- sequence
def generate_sequence(out_root, sequence: str, conf: dict, log=None) -> None:
    """Render one sequence into ``out_root`` (KITTI odometry layout); written to a temporary folder first
    and renamed when complete, so an interrupted run leaves nothing that looks finished."""
    from tqdm import tqdm

    log = log or get_logger()
    out_root = Path(out_root)
    W, H, N = int(conf["width"]), int(conf["height"]), int(conf["num_frames"])
    speed = float(conf.get("speed", 1.0))
    K = intrinsics(W, H)
    rng, road, poses, (s_min, s_max) = sequence_path(conf, sequence)
    rects, movers = make_scene(rng, road, s_min, s_max, conf)
    # exposure: mean-reverting log-gain random walk
    gains = np.ones(N)
    if conf.get("exposure_changes", True):
        g = 0.0
        for t in range(N):
            g = 0.85 * g + rng.normal(0, 0.06)
            gains[t] = float(np.exp(np.clip(g, -0.3, 0.3)))
    vig = vignette(W, H, K) if conf.get("vignetting", True) else None
    noise_rng = np.random.default_rng(sequence_seed(int(conf.get("seed", 0)) + 1, sequence))
    seq_dir = out_root / "sequences" / sequence
    tmp = temporary_path(out_root / "sequences" / f".{sequence}")  # a folder of its own per run
    pose_tmp = temporary_path(out_root / "poses" / f".{sequence}.txt")
    try:
        for sub in ("image_2", "image_3", "depth_2"):
            (tmp / sub).mkdir(parents=True)
        world_from_road = np.linalg.inv(poses[0])
        stereo_offset = np.eye(4)
        stereo_offset[0, 3] = BASELINE
        static_bounds = rect_bounds(rects)
        for t in tqdm(range(N), desc=f"render {sequence}", disable=None, mininterval=2.0):
            moving = mover_rects(road, movers, t, speed)
            scene = rects + moving
            bounds = tuple(np.concatenate(pair) for pair in zip(static_bounds, rect_bounds(moving)))
            left, depth, _ = render(scene, poses[t], K, W, H, conf, bounds)
            right, _, _ = render(scene, poses[t] @ stereo_offset, K, W, H, conf, bounds)
            name = f"{t:06d}.png"
            for sub, rad in (("image_2", left), ("image_3", right)):
                img = to_uint8(rad, gains[t], vig, float(conf.get("noise_std", 0.0)), noise_rng)
                cv2.imwrite(str(tmp / sub / name), img[..., ::-1])
            write_depth_png(tmp / "depth_2" / name, depth)
            if t % 20 == 0:
                log.info("sequence %s: rendered frame %d/%d", sequence, t + 1, N)
        P0 = np.hstack([K, np.zeros((3, 1))])
        P1 = np.hstack([K, K @ np.array([[-BASELINE], [0.0], [0.0]])])
        with open(tmp / "calib.txt", "w") as f:
            for name, P in (("P0", P0), ("P1", P1), ("P2", P0), ("P3", P1)):
                f.write(f"{name}: " + " ".join(f"{v:.12e}" for v in P.reshape(-1)) + "\n")
        np.savetxt(tmp / "times.txt", np.arange(N) * 0.1, fmt="%.6e")
        (tmp / "generator.json").write_text(
            json.dumps(
                dict(conf=conf, sequence=sequence, gains=gains.tolist(), num_moving_objects=len(movers)), indent=1
            )
        )
        (out_root / "poses").mkdir(parents=True, exist_ok=True)
        write_poses_file(pose_tmp, world_from_road @ poses)
        if seq_dir.exists():
            shutil.rmtree(seq_dir)
        os.replace(tmp, seq_dir)
        os.replace(pose_tmp, out_root / "poses" / f"{sequence}.txt")
    except BaseException:
        remove_quietly(tmp)
        remove_quietly(pose_tmp)
        raise
    log.info("sequence %s: %d frames of %dx%d written to %s", sequence, N, W, H, seq_dir)


def write_manifest(path, data_root, sequences=("00",), dataset: str = "s"):
    """A data manifest of one synthetic dataset ``dataset`` whose rendered sequences lie under ``data_root`` (the
    ``out_root`` of ``generate_sequence``), every sequence in the train split: the manifest a benchmark or a test
    runs the stages on. Written atomically; returns ``path``."""
    import yaml

    entry = dict(
        format="synthetic",
        root=str(data_root),
        sequences=list(sequences),
        camera="image_2",
        stereo_camera="image_3",
        splits=dict(train=list(sequences)),
    )
    write_text_atomic(path, yaml.safe_dump(dict(datasets={dataset: entry})))
    return Path(path)


def write_preview(out_png, root, sequence: str, frames=(0, 1, 2)) -> None:
    """A picture of a few generated frames (left image) next to their depth (inverse-depth colour map)."""
    from preprocess.data.sequence import read_depth_png, read_image

    root = Path(root)
    rows = []
    for t in frames:
        img = read_image(root / "sequences" / sequence / "image_2" / f"{t:06d}.png")
        d = read_depth_png(root / "sequences" / sequence / "depth_2" / f"{t:06d}.png")
        inv = np.where(d > 0, 1.0 / np.maximum(d, 1e-3), 0)
        scale = np.percentile(inv[d > 0], 99) if (d > 0).any() else 1.0
        vis = cv2.applyColorMap(np.clip(inv / scale * 255, 0, 255).astype(np.uint8), cv2.COLORMAP_MAGMA)
        vis[d == 0] = 0
        rows.append(np.hstack([img, vis]))
    out = np.vstack(rows)
    with atomic_output(out_png, suffix=".png") as tmp:
        if not cv2.imwrite(str(tmp), out):
            raise DataError(out_png, "could not write the preview image")


@cli_entry
def main(argv=None):
    p = argparse.ArgumentParser(description="Render embedded KITTI-like sequences (synthetic format).")
    p.add_argument("--root", type=Path, required=True, help="dataset root to write (KITTI odometry layout)")
    p.add_argument("--sequence", required=True, help="sequence name, e.g. 00")
    p.add_argument("--conf", help="generator settings as JSON (the manifest's synthetic block); needed to render")
    p.add_argument("--preview", type=Path, help="also write this preview PNG of the first frames")
    p.add_argument("--preview-only", action="store_true", help="only write --preview of a rendered sequence")
    args = p.parse_args(argv)
    if args.preview_only and not args.preview:
        p.error("--preview-only needs --preview")
    if not args.preview_only and args.conf is None:
        p.error("--conf is required to render a sequence")
    check_output_paths(args.root, args.preview)
    if not args.preview_only:
        generate_sequence(args.root, args.sequence, parse_conf_json(args.conf))
    if args.preview:
        write_preview(args.preview, args.root, args.sequence)


if __name__ == "__main__":
    main()
