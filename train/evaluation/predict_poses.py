"""The camera trajectory of a folder of images with a trained pose network, without the workflow.

    python -m train.evaluation.predict_poses WEIGHTS FOLDER --out traj.txt [--format kitti|tum] [--fps 10]
        [--intrinsics fx,fy,cx,cy --distortion=k1,k2,p1,p2[,k3...]] [--device auto]

The frames (``.png`` / ``.jpg`` in file-name order) go through the pose network in snippets of the training
length (every window of L consecutive frames); the snippet motions are averaged per frame pair and chained
(``train.evaluation.evaluate.chain_snippets``, the evaluation's full-trajectory protocol) into camera-to-world
poses, the first frame at the origin, written as KITTI (12 numbers per line) or TUM (``t tx ty tz qx qy qz qw``,
t = index / fps). The translation is in the network's units (one unknown scale for a monocular network).
With ``--distortion`` (and ``--intrinsics``, pixels of the images as stored) the frames are undistorted first,
as the ``image_folder`` data stage does for training. Frames smaller than the training size are refused unless
``--allow-upscale``; an aspect ratio more than 10 % off the training size's is stretched, with a warning.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

from preprocess.data.image_folder import intrinsics_matrix, undistort_image, undistorted_camera, undistortion_maps
from preprocess.data.kitti import write_poses_file
from preprocess.data.sequence import read_image
from preprocess.data.tum import write_tum
from preprocess.utils.errors import DataError, cli_entry
from preprocess.utils.outputs import atomic_output

from ..options import positive_float
from ..trainer import load_model, pick_device
from .evaluate import chain_snippets
from .predict_depth import SizeCheck, list_images, network_input, size_arg, training_size


def number_list(counts, positive: int = 0):
    """argparse type: comma-separated finite numbers, as many as one of ``counts``; the first ``positive`` of
    them above 0."""

    def parse(text: str) -> np.ndarray:
        try:
            vals = np.array([float(v) for v in text.split(",")])
        except ValueError:
            raise argparse.ArgumentTypeError(f"not a comma-separated list of numbers: {text!r}") from None
        if len(vals) not in counts:
            raise argparse.ArgumentTypeError(f"expected {' or '.join(map(str, counts))} numbers, got {len(vals)}")
        if not np.isfinite(vals).all():
            raise argparse.ArgumentTypeError(f"not finite numbers: {text!r}")
        if (vals[:positive] <= 0).any():
            raise argparse.ArgumentTypeError(f"the first {positive} numbers must be above 0: {text!r}")
        return vals

    return parse


def frames_tensor(files, size, lens=None, check=None) -> torch.Tensor:
    """(N, 3, H, W) float32 RGB in [0, 1] at the training size; with ``lens`` = (K, distortion) the frames are
    undistorted first (the maps computed once, for the first frame's size, which every frame must have).
    ``check(path, image)``: called on the first frame (``SizeCheck``)."""
    out, first, maps = [], None, None
    for p in files:
        img = read_image(p)
        if first is None:
            if check is not None:
                check(p, img)
            first = img.shape[:2]
            if lens is not None:
                K, dist = lens
                size_wh = (img.shape[1], img.shape[0])
                maps = undistortion_maps(K, dist, undistorted_camera(K, dist, size_wh), size_wh)
        elif img.shape[:2] != first:
            raise DataError(p, f"image is {img.shape[1]}x{img.shape[0]}, the first frame is {first[1]}x{first[0]}")
        out.append(network_input(img if maps is None else undistort_image(img, maps), size))
    return torch.stack(out)


@torch.no_grad()
def predict_trajectory(model, frames: torch.Tensor, device, batch: int = 8) -> np.ndarray:
    """Camera-to-world poses (N, 4, 4) of N frames, chained from every snippet of the training length."""
    from tqdm import tqdm

    L = model.pose.num_sources + 1
    n = len(frames)
    if n < L:
        raise ValueError(f"{n} frames, fewer than one snippet of {L}")
    mid = L // 2
    snippets = np.array([list(range(t, t + L)) for t in range(n - L + 1)])
    poses = []
    for k in tqdm(range(0, len(snippets), batch), desc="poses", disable=None, mininterval=2.0):
        sn = snippets[k : k + batch]
        tgt = frames[sn[:, mid]].to(device)
        src = torch.stack([frames[sn[:, j]] for j in range(L) if j != mid], 1).to(device)
        poses.append(model.poses(tgt, src).cpu().numpy())
    return chain_snippets(np.concatenate(poses), snippets, n)


@cli_entry
def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("weights", type=Path, help="weights.pt of a training run with a pose network")
    p.add_argument("folder", type=Path, help="folder of .png/.jpg frames, in file-name order")
    p.add_argument("--out", type=Path, required=True, help="trajectory file to write")
    p.add_argument("--format", choices=["kitti", "tum"], default="kitti", help="KITTI (3x4 per line) or TUM")
    p.add_argument("--fps", type=positive_float, default=10.0, help="frame rate for the TUM time stamps, Hz")
    p.add_argument(
        "--intrinsics",
        type=number_list((4,), positive=2),
        help="fx,fy,cx,cy in pixels of the frames as stored (with --distortion)",
    )
    p.add_argument(
        "--distortion",
        type=number_list((4, 5, 8, 12, 14)),
        help="OpenCV coefficients k1,k2,p1,p2[,k3...]: undistort the frames first",
    )
    p.add_argument(
        "--size", type=size_arg, help="WIDTHxHEIGHT the networks run at (default: the training size in weights.pt)"
    )
    p.add_argument(
        "--allow-upscale", action="store_true", help="resize frames smaller than the training size up (else refused)"
    )
    p.add_argument("--device", default="auto", help="auto (CUDA if present), cpu or cuda")
    a = p.parse_args(argv)
    if a.distortion is not None and a.intrinsics is None:
        p.error("--distortion needs --intrinsics fx,fy,cx,cy")
    if not a.folder.is_dir():
        raise DataError(a.folder, "frame folder not found")
    lens = None
    if a.distortion is not None:
        fx, fy, cx, cy = a.intrinsics
        lens = (intrinsics_matrix(dict(fx=fx, fy=fy, cx=cx, cy=cy)), a.distortion)
    # without --distortion, --intrinsics is only validated: the pose network itself does not take K
    device = pick_device(a.device)
    model = load_model(a.weights, device)
    if model.pose is None:
        raise DataError(a.weights, f"variant {model.opts.variant} has no pose network (it trains with weak poses)")
    files = list_images(a.folder)
    L = model.pose.num_sources + 1
    if len(files) < L:
        raise DataError(a.folder, f"{len(files)} frames, fewer than one snippet of {L}")
    size = training_size(model, a.size)
    frames = frames_tensor(files, size, lens, SizeCheck(size, a.allow_upscale))
    traj = predict_trajectory(model, frames, device)
    with atomic_output(a.out) as tmp:
        if a.format == "kitti":
            write_poses_file(tmp, traj)
        else:
            write_tum(tmp, np.arange(len(traj)) / a.fps, traj)
    print(f"{len(traj)} poses written to {a.out} ({a.format})", file=sys.stderr)


if __name__ == "__main__":
    main()
