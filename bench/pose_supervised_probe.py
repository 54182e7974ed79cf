"""Probe: can the pose network learn turning from the embedded training sequences at all?

Trains SfMLearner's pose network *alone*, supervised by the ground-truth target-to-source motion (L1 on the
translation in metres and on the Euler angles x 100), on the training caches, and reports after every
``--every`` steps the correlation of predicted and true yaw on the test cache, per source slot. Separates
"the data cannot teach turning" from "the self-supervised losses cannot": with no augmentation the network
memorises which training scene turns which way; with the yaw augmentation (``train.data.Augment.yaw_deg``)
it has to read the turn from the images.

    python bench/pose_supervised_probe.py --yaw-deg 2 --flip 1 --steps 1000
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from train.data import Augment, SnippetDataset  # noqa: E402
from train.geometry import matrix_to_euler  # noqa: E402
from train.networks import PoseNet  # noqa: E402


def pose_vector(T: torch.Tensor) -> torch.Tensor:
    """(..., 4, 4) -> (..., 6) translation and Euler angles, as the pose network outputs them."""
    return torch.cat([T[..., :3, 3], matrix_to_euler(T[..., :3, :3])], -1).float()


def yaw_correlation(net, ds, batch=16) -> tuple[list, float, float]:
    """Per-slot correlation of predicted and true yaw, and the std of each (degrees), over a dataset."""
    net.eval()
    P, G = [], []
    with torch.no_grad():
        for s in range(0, len(ds), batch):
            items = [ds[i] for i in range(s, min(len(ds), s + batch))]
            P.append(net(torch.stack([x["target"] for x in items]), torch.stack([x["sources"] for x in items])))
            G.append(pose_vector(torch.stack([x["gt_pose"] for x in items]).double()))
    net.train()
    yp, yg = np.degrees(torch.cat(P)[..., 4].numpy()), np.degrees(torch.cat(G)[..., 4].numpy())
    corr = [float(np.corrcoef(yp[:, j], yg[:, j])[0, 1]) for j in range(yp.shape[1])]
    return corr, float(yp.std(0).mean()), float(yg.std(0).mean())


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--train-caches", nargs="+", default=[f"results/synthetic/0{k}/train_cache.h5" for k in (0, 1)])
    p.add_argument("--test-cache", default="results/synthetic/03/train_cache.h5")
    p.add_argument("--yaw-deg", type=float, default=0.0, help="yaw augmentation of the sources, +- degrees")
    p.add_argument("--flip", type=int, default=0, help="1: horizontal flip of half the snippets")
    p.add_argument("--steps", type=int, default=1000)
    p.add_argument("--every", type=int, default=200)
    p.add_argument("--lr", type=float, default=1e-4)
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(a.seed)
    train = SnippetDataset(a.train_caches, augment=Augment(flip=bool(a.flip), yaw_deg=a.yaw_deg), seed=a.seed)
    test = SnippetDataset([a.test_cache])
    train_plain = SnippetDataset(a.train_caches[:1])
    net = PoseNet(train[0]["sources"].shape[0], 0.01, 0.1)
    opt = torch.optim.Adam(net.parameters(), a.lr)
    weight = torch.tensor([1, 1, 1, 100, 100, 100.0])
    t0, epoch, order = time.time(), 0, []
    print("| steps | s | loss | test yaw corr (per slot) | test pred / true yaw std (deg) | train yaw corr |")
    print("|---|---|---|---|---|---|")
    for step in range(1, a.steps + 1):
        if not order:
            train.set_epoch(epoch)
            order = list(np.random.default_rng([a.seed, epoch]).permutation(len(train)))
            epoch += 1
        items = [train[order.pop()] for _ in range(min(4, len(order)))]
        pred = net(torch.stack([x["target"] for x in items]), torch.stack([x["sources"] for x in items]))
        loss = ((pred - pose_vector(torch.stack([x["gt_pose"] for x in items]).double())).abs() * weight).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        if step % a.every == 0 or step == a.steps:
            c3, sp, sg = yaw_correlation(net, test)
            c0, _, _ = yaw_correlation(net, train_plain)
            print(
                f"| {step} | {time.time() - t0:.0f} | {loss.item():.3f} | {' / '.join(f'{c:.2f}' for c in c3)} | "
                f"{sp:.3f} / {sg:.3f} | {' / '.join(f'{c:.2f}' for c in c0)} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
