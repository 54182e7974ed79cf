"""Inference on one cached sequence: predicted depth of every frame and predicted pose of every snippet.

Output ``.npz``: ``depth`` (N, H, W) float16 at the training resolution (the network's units; median scaling
happens in the evaluation), ``snippets`` (S, L) frame indices, ``poses`` (S, L - 1, 4, 4) target-to-source
motions from the pose network (absent for Direct-Weak-Pose, which has none), ``windows`` (W, L) every window of
L consecutive frames and ``window_poses`` (W, L - 1, 4, 4) their motions (the cache keeps only the snippets of
verified pairs and moving frames; the evaluation scores both), ``frame_ids``.
``--untrained`` evaluates freshly initialised networks with the same options (the reference row).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from preprocess.utils import h5io
from preprocess.utils.errors import DataError, cli_entry
from preprocess.utils.h5io import open_cache
from preprocess.utils.outputs import atomic_output

from ..model import DepthPoseModel
from ..trainer import load_model


@torch.no_grad()
def window_poses(model: DepthPoseModel, images: torch.Tensor, windows: np.ndarray, batch: int = 8) -> np.ndarray:
    """(W, L - 1, 4, 4) target-to-source motions the pose network predicts for each window (the target in the
    middle), in batches of ``batch`` windows."""
    mid = windows.shape[1] // 2
    poses = []
    for k in range(0, len(windows), batch):
        sn = windows[k : k + batch]
        tgt = images[sn[:, mid]]
        src = torch.stack([images[sn[:, j]] for j in range(sn.shape[1]) if j != mid], 1)
        poses.append(model.poses(tgt, src))
    return torch.cat(poses).numpy()


# S = diag(-1, 1, 1, 1): the mirror of the camera's x axis; a motion T of a mirrored sequence is S T S unmirrored
MIRROR = np.diag([-1.0, 1.0, 1.0, 1.0])


def mirror_through_camera(images: np.ndarray, cx: float) -> np.ndarray:
    """Images (N, H, W, C) of the world mirrored left to right (X -> -X in the camera), seen through the same
    camera: pixel x -> 2 c_x - x (centres at integers), ``cx`` the principal point's x in pixels. An exact flip
    where c_x is the image's centre; else the flip and a bilinear shift by 2 c_x - (W - 1) pixels, whose band
    repeats the edge. Its own inverse, but for that band."""
    import cv2

    h, w, c = images.shape[1:]
    out = np.ascontiguousarray(images[:, :, ::-1])
    d = 2.0 * cx - (w - 1)
    if abs(d) < 1e-6:
        return out
    A = np.array([[1.0, 0.0, d], [0.0, 1.0, 0.0]])
    flags = dict(flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    return np.stack([cv2.warpAffine(im, A, (w, h), **flags).reshape(h, w, c) for im in out])


@torch.no_grad()
def predict(model: DepthPoseModel, cache, batch: int = 8, mirror: bool = False) -> dict:
    """Depth of every frame; with a pose network, the motions of the cache's snippets (``poses``) and of every
    window of as many consecutive frames (``windows``, ``window_poses``: the test windows the cache dropped, an
    unverified pair or a static frame, are scored too).

    ``mirror``: the networks see every image mirrored left to right through the cache's own K
    (``mirror_through_camera``), the sequence a mirrored world would give (its turns the other way); depth is
    mapped back the same way and every motion T by S T S, so the outputs compare with the cache's own ground
    truth. A network that reads the turns from the images scores the same both ways; one that learned which way
    its training scenes turn does not."""
    with open_cache(cache, "train_cache") as f:
        hwc = f["images"][()].astype(np.float32) / 255.0
        snippets = f["snippets"][()]
        frame_ids = np.array(h5io.read_strings(f["frame_ids"]), dtype=str)  # UTF-8 in the cache
        cx = float(f["K"][0, 2])
    if mirror:
        hwc = mirror_through_camera(hwc, cx)
    images = torch.from_numpy(hwc).permute(0, 3, 1, 2)
    if images.shape[1] == 1:
        images = images.expand(-1, 3, -1, -1)
    depth = torch.cat([model.depth(images[k : k + batch])[1] for k in range(0, len(images), batch)])[:, 0].numpy()
    if mirror:  # x -> 2 c_x - x is its own inverse
        depth = mirror_through_camera(depth[..., None], cx)[..., 0]
    out = dict(depth=depth.astype(np.float16), snippets=snippets, frame_ids=frame_ids)
    if model.pose is not None:
        L = model.num_sources + 1
        windows = np.array(h5io.snippet_windows(len(images), L), np.int32).reshape(-1, L)
        if len(windows):
            out["windows"] = windows
            out["window_poses"] = window_poses(model, images, windows, batch)
            if mirror:
                out["window_poses"] = (MIRROR @ out["window_poses"] @ MIRROR).astype(np.float32)
        if len(snippets):  # the cache's snippets are some of these windows: window k starts at frame k
            if not np.array_equal(windows[snippets[:, 0]], snippets):
                raise DataError(cache, "snippets that are not windows of consecutive frames")
            out["poses"] = out["window_poses"][snippets[:, 0]]
    return out


@cli_entry
def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--weights", type=Path, required=True, help="weights.pt of a training run")
    p.add_argument("--cache", type=Path, required=True, help="train_cache.h5 of the sequence to predict")
    p.add_argument("--out", type=Path, required=True, help=".npz to write")
    p.add_argument("--untrained", action="store_true", help="use freshly initialised networks (same options and seed)")
    p.add_argument("--threads", type=int, default=0, help="torch CPU threads (0 = default)")
    a = p.parse_args(argv)
    if a.threads:
        torch.set_num_threads(a.threads)
    model = load_model(a.weights)
    if a.untrained:
        torch.manual_seed(model.opts.seed)
        model = DepthPoseModel(model.opts, model.num_sources).eval()
    out = predict(model, a.cache)
    with atomic_output(a.out, suffix=".npz") as tmp:
        np.savez_compressed(tmp, **out)


if __name__ == "__main__":
    main()
