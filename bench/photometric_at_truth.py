"""Diagnostic: a trained run's photometric objective at its predicted poses against the true poses.

For every snippet of the given caches (no augmentation), the run's own loss (``train.model.batch_losses``: the
masked L1 + SSIM image term, summed over the sources) is evaluated with the run's depth and four target-to-source
motions: the pose network's; the ground truth's rotation and translation direction at the predicted translation's
length (the true motion at the network's depth scale); the true rotation with the predicted translation; the
predicted rotation with the true direction. If the predicted motions score lower than the true ones, the
objective itself prefers them; if higher, the pose network has not found the objective's minimum.

    python bench/photometric_at_truth.py --run RUN --caches results/synthetic/0{4,5}/train_cache.h5
"""

from __future__ import annotations

import torch
from pose_run import parse_pose_run

from train.data import SnippetDataset
from train.losses import unit
from train.model import batch_losses


def with_motion(T: torch.Tensor, R: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """A copy of the motions T (..., 4, 4) with rotation R (..., 3, 3) and translation t (..., 3)."""
    M = T.clone()
    M[..., :3, :3] = R
    M[..., :3, 3] = t
    return M


def photometric_at_truth(model, caches, batch_size: int = 8) -> tuple[dict, int]:
    """Mean image term of the run's loss over every snippet of ``caches`` for each candidate motion, and the
    number of snippets."""
    data = torch.utils.data.DataLoader(SnippetDataset(caches), batch_size=batch_size, shuffle=False)
    network_poses = model.poses
    sums: dict[str, float] = {}
    count = 0
    try:
        with torch.no_grad():
            for batch in data:
                if "gt_pose" not in batch:
                    raise SystemExit("the caches hold no ground-truth poses")
                T = network_poses(batch["target"], batch["sources"])
                G = batch["gt_pose"].to(T.dtype)
                length = T[..., :3, 3].norm(dim=-1, keepdim=True)
                direction = unit(G[..., :3, 3])
                candidates = {
                    "predicted": T,
                    "true (at the predicted length)": with_motion(T, G[..., :3, :3], direction * length),
                    "true rotation, predicted translation": with_motion(T, G[..., :3, :3], T[..., :3, 3]),
                    "predicted rotation, true direction": with_motion(T, T[..., :3, :3], direction * length),
                }
                for name, M in candidates.items():
                    model.poses = lambda target, sources, M=M: M
                    _, terms = batch_losses(model, batch, model.opts)
                    sums[name] = sums.get(name, 0.0) + float(terms["photometric"]) * len(batch["target"])
                count += len(batch["target"])
    finally:
        model.poses = network_poses
    return {k: v / max(count, 1) for k, v in sums.items()}, count


def main():
    a, model = parse_pose_run(__doc__.splitlines()[0], "train_cache.h5 files with ground-truth poses")
    means, count = photometric_at_truth(model, a.caches)
    print(f"{a.run}: {count} snippets")
    print("| motion | image term of the loss | ratio to predicted |")
    print("|---|---|---|")
    for name, value in means.items():
        print(f"| {name} | {value:.4f} | {value / means['predicted']:.2f} |")


if __name__ == "__main__":
    main()
