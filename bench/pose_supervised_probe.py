"""Probe: can the pose network learn turning from the embedded training sequences at all?

Trains SfMLearner's pose network *alone* on the training caches, and reports after every ``--every`` steps
the correlation of predicted and true yaw on the test cache per source slot, and the slope of the predicted
on the true yaw (1 = the turns at their true size, 0 = none). Two losses:

- ``--loss supervised``: the ground-truth target-to-source motion (L1 on the translation in metres and on the
  Euler angles x 100). Separates "the data cannot teach turning" from "the self-supervised losses cannot":
  with no augmentation the network memorises which training scene turns which way; with the yaw
  augmentation (``train.data.Augment.yaw_deg``) it has to read the turn from the images.
- ``--loss photometric``: the training's own loss (``train.model.batch_losses`` of ``--variant``: image loss,
  mask, epipolar term) with the *ground-truth* depth in place of the depth network, mean-normalised as the
  training warps it. Separates "the self-supervised pose losses shrink the turns" from "the learned depth
  lets a sideways motion explain them".

    python bench/pose_supervised_probe.py --yaw-deg 2 --flip 1 --steps 1000
    python bench/pose_supervised_probe.py --loss photometric --yaw-deg 1 --flip 1 --steps 1000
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
from train.model import DepthPoseModel, batch_losses  # noqa: E402
from train.networks import PoseNet  # noqa: E402
from train.options import Options  # noqa: E402


def pose_vector(T: torch.Tensor) -> torch.Tensor:
    """(..., 4, 4) -> (..., 6) translation and Euler angles, as the pose network outputs them."""
    return torch.cat([T[..., :3, 3], matrix_to_euler(T[..., :3, :3])], -1).float()


class GroundTruthDepthModel(DepthPoseModel):
    """The training's model with the depth network replaced by the batch's ground-truth depth (no depth
    parameters): ``batch_losses`` then trains the pose network alone on the training's own loss."""

    def __init__(self, opts: Options, num_sources: int):
        super().__init__(opts, num_sources)
        del self.encoder, self.decoder
        self.gt_depth = None

    def depth(self, image):
        """The ground truth, metres; unknown pixels (0: the sky of the embedded set) at ``max_depth``."""
        d = torch.where(self.gt_depth > 0, self.gt_depth, self.opts.max_depth)
        d = d.clamp(min=self.opts.min_depth, max=self.opts.max_depth)
        return d.reciprocal(), d


def yaw_correlation(net, ds, batch=16) -> tuple[list, list, float, float]:
    """Per-slot correlation and slope (predicted on true) of the yaw, and the std of each (degrees)."""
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
    slope = [float(np.polyfit(yg[:, j], yp[:, j], 1)[0]) for j in range(yp.shape[1])]
    return corr, slope, float(yp.std(0).mean()), float(yg.std(0).mean())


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
    p.add_argument("--loss", choices=["supervised", "photometric"], default="supervised")
    p.add_argument("--variant", default="pairwise_matching", help="photometric: the variant whose loss trains")
    p.add_argument("--w-geo", type=float, default=None, help="photometric: w_g instead of the variant's")
    a = p.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(a.seed)
    train = SnippetDataset(a.train_caches, augment=Augment(flip=bool(a.flip), yaw_deg=a.yaw_deg), seed=a.seed)
    test = SnippetDataset([a.test_cache])
    train_plain = SnippetDataset(a.train_caches[:1])
    num_sources = train[0]["sources"].shape[0]
    if a.loss == "photometric":
        opts = Options(variant=a.variant).apply_variant()
        if a.w_geo is not None:
            opts.w_geo = a.w_geo
        model = GroundTruthDepthModel(opts, num_sources)
        net = model.pose
    else:
        net = PoseNet(num_sources, 0.01, 0.1)
    opt = torch.optim.Adam(net.parameters(), a.lr)
    weight = torch.tensor([1, 1, 1, 100, 100, 100.0])
    t0, epoch, order = time.time(), 0, []
    print(
        "| steps | s | loss | test yaw corr (per slot) | test yaw slope | test pred / true yaw std (deg) "
        "| train yaw corr | train yaw slope |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for step in range(1, a.steps + 1):
        if not order:
            train.set_epoch(epoch)
            order = list(np.random.default_rng([a.seed, epoch]).permutation(len(train)))
            epoch += 1
        items = [train[order.pop()] for _ in range(min(4, len(order)))]
        if a.loss == "photometric":
            batch = {k: torch.stack([x[k] for x in items]) for k in items[0] if k != "index"}
            model.gt_depth = batch["depth"]
            loss, _ = batch_losses(model, batch, opts)
        else:
            pred = net(torch.stack([x["target"] for x in items]), torch.stack([x["sources"] for x in items]))
            loss = ((pred - pose_vector(torch.stack([x["gt_pose"] for x in items]).double())).abs() * weight).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        if step % a.every == 0 or step == a.steps:
            c3, b3, sp, sg = yaw_correlation(net, test)
            c0, b0, _, _ = yaw_correlation(net, train_plain)

            def fmt(v):
                return " / ".join(f"{c:.2f}" for c in v)

            print(
                f"| {step} | {time.time() - t0:.0f} | {loss.item():.3f} | {fmt(c3)} | {fmt(b3)} | "
                f"{sp:.3f} / {sg:.3f} | {fmt(c0)} | {fmt(b0)} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
