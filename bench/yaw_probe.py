"""Probe of a trained pose network: how much of a turn it reports, on augmented and on plain snippets.

For trained weights (``weights.pt``), regresses the predicted yaw of every target-to-source motion on the true
one (the slope: 1 = turns at their true size, 0 = none) and the predicted sideways direction of travel
(t_x / |t|, which a pose network may use to explain a turn instead) on the true yaw, per source slot, on: the
training caches with the yaw augmentation of ``--yaw-deg`` (the true yaw then includes the augmentation's
turn), the same caches without it, and the test cache. Separates "the network cannot report large turns"
from "it reports the augmentation's turns but not the scene's".

    python bench/yaw_probe.py WEIGHTS --train-caches results/synthetic/0{0,1}/train_cache.h5 \\
        --test-cache results/synthetic/03/train_cache.h5 --yaw-deg 1
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from train.data import Augment, SnippetDataset  # noqa: E402
from train.trainer import load_model  # noqa: E402


def yaw_of(R: np.ndarray) -> np.ndarray:
    """Rotation about the camera's y axis (down), degrees, of (..., 3, 3)."""
    return np.degrees(np.arctan2(R[..., 0, 2], R[..., 2, 2]))


def probe(model, ds, batch=8) -> dict:
    P, G = [], []
    with torch.no_grad():
        for s in range(0, len(ds), batch):
            items = [ds[i] for i in range(s, min(len(ds), s + batch))]
            T = model.poses(torch.stack([x["target"] for x in items]), torch.stack([x["sources"] for x in items]))
            P.append(T.numpy())
            G.append(torch.stack([x["gt_pose"] for x in items]).numpy())
    P, G = np.concatenate(P), np.concatenate(G)
    yp, yg = yaw_of(P[..., :3, :3]), yaw_of(G[..., :3, :3])
    side = P[..., 0, 3] / np.linalg.norm(P[..., :3, 3], axis=-1)
    slots = range(yp.shape[1])
    return dict(
        yaw_slope=[float(np.polyfit(yg[:, j], yp[:, j], 1)[0]) for j in slots],
        yaw_corr=[float(np.corrcoef(yg[:, j], yp[:, j])[0, 1]) for j in slots],
        side_corr=[float(np.corrcoef(yg[:, j], side[:, j])[0, 1]) for j in slots],
        true_yaw_std=float(yg.std()),
        pred_yaw_std=float(yp.std()),
    )


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("weights", type=Path)
    p.add_argument("--train-caches", nargs="+", required=True)
    p.add_argument("--test-cache", required=True)
    p.add_argument("--yaw-deg", type=float, default=1.0, help="the augmentation the network was trained with")
    a = p.parse_args()
    torch.set_num_threads(1)
    model = load_model(a.weights)
    sets = {
        f"train, yaw +-{a.yaw_deg:g} deg": SnippetDataset(a.train_caches, augment=Augment(yaw_deg=a.yaw_deg), seed=1),
        "train, plain": SnippetDataset(a.train_caches),
        "test, plain": SnippetDataset([a.test_cache]),
    }
    print("| data | true / predicted yaw std (deg) | yaw slope per slot | yaw corr | corr of t_x/|t| with true yaw |")
    print("|---|---|---|---|---|")
    for name, ds in sets.items():
        r = probe(model, ds)

        def f(v):
            return " / ".join(f"{x:.2f}" for x in v)

        print(
            f"| {name} | {r['true_yaw_std']:.3f} / {r['pred_yaw_std']:.3f} | {f(r['yaw_slope'])} | "
            f"{f(r['yaw_corr'])} | {f(r['side_corr'])} |"
        )


if __name__ == "__main__":
    main()
