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
from preprocess.utils.errors import cli_entry
from preprocess.utils.h5io import open_cache
from preprocess.utils.outputs import atomic_output

from ..model import DepthPoseModel
from ..trainer import load_model


def every_window(n_frames: int, length: int) -> np.ndarray:
    """(W, length) frame indices of every window of ``length`` consecutive frames, in order."""
    return np.array([np.arange(t, t + length) for t in range(n_frames - length + 1)], np.int32).reshape(-1, length)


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


@torch.no_grad()
def predict(model: DepthPoseModel, cache, batch: int = 8) -> dict:
    """Depth of every frame; with a pose network, the motions of the cache's snippets (``poses``) and of every
    window of as many consecutive frames (``windows``, ``window_poses``: the test windows the cache dropped, an
    unverified pair or a static frame, are scored too)."""
    with open_cache(cache, "train_cache") as f:
        images = torch.from_numpy(f["images"][()]).float().div(255.0).permute(0, 3, 1, 2)
        if images.shape[1] == 1:
            images = images.expand(-1, 3, -1, -1)
        snippets = f["snippets"][()]
        frame_ids = np.array(h5io.read_strings(f["frame_ids"]), dtype=str)  # UTF-8 in the cache
    depth = torch.cat([model.depth(images[k : k + batch])[1] for k in range(0, len(images), batch)])[:, 0]
    out = dict(depth=depth.numpy().astype(np.float16), snippets=snippets, frame_ids=frame_ids)
    if model.pose is not None:
        windows = every_window(len(images), model.num_sources + 1)
        if len(snippets):
            out["poses"] = window_poses(model, images, snippets, batch)
        if len(windows):
            out["windows"] = windows
            out["window_poses"] = window_poses(model, images, windows, batch)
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
