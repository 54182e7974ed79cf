"""Diagnostic: how hard each term of the weak-pose prior pulls on the pose network's raw output.

The prior (``train.losses.pose_prior_loss``) is w_r |euler_pred - euler_weak| + w_t |unit(t_pred) - unit(t_weak)|.
The pose network outputs raw numbers times a factor (``pose_rotation_scale`` on the Euler angles,
``pose_translation_scale`` on the translation), so what a term does to the network is its gradient on the raw
output: the gradient on the scaled output times the factor. For every snippet of the given caches (no
augmentation), at the run's own predicted motions against the cached weak poses, this prints the mean norm of
the Euler term's gradient on the raw rotation and of the direction term's gradient on the raw translation (each
at weight 1), and their ratio at each rotation factor and w_r: a ratio near 1 means the two terms pull evenly.
The gradient on the scaled output does not depend on the factor at the same motions, so every row is exact for
those motions. The direction term's pull grows as 1 / |t_pred| (the network's units), so slow frames pull hardest.

    python bench/prior_balance.py --run RUN --caches results/synthetic/0{4,5}/train_cache.h5
"""

from __future__ import annotations

import torch
from pose_run import parse_pose_run

from train.data import SnippetDataset
from train.geometry import pose_vec_to_matrix
from train.losses import pose_prior_loss

ROTATION_SCALES = (0.01, 0.1)
ROTATION_WEIGHTS = (1.0, 10.0, 100.0)


def prior_gradients(model, caches, batch_size: int = 8) -> dict:
    """Per valid source of every snippet: the norm of d(Euler term)/d(scaled rotation output) and of
    d(direction term)/d(scaled translation output), each term at weight 1, and the predicted translation's
    length (the network's units), as flat tensors."""
    data = torch.utils.data.DataLoader(SnippetDataset(caches), batch_size=batch_size, shuffle=False)
    rot, trans, length = [], [], []
    for batch in data:
        with torch.no_grad():
            vec = model.pose(batch["target"], batch["sources"]).float()  # (B, L - 1, 6), scaled
        weak, valid = batch["weak_pose"].float(), batch["weak_valid"]
        for s in range(vec.shape[1]):
            keep = valid[:, s]
            if not keep.any():
                continue
            x = vec[keep, s].clone().requires_grad_()
            T, ones = pose_vec_to_matrix(x), torch.ones(len(x), dtype=torch.bool)
            # the prior is a mean over samples: times their count, each sample's own gradient
            euler = pose_prior_loss(T, weak[keep, s], ones, 1.0, 0.0) * len(x)
            direction = pose_prior_loss(T, weak[keep, s], ones, 0.0, 1.0) * len(x)
            (grad_euler,) = torch.autograd.grad(euler, x, retain_graph=True)
            (grad_direction,) = torch.autograd.grad(direction, x)
            rot.append(grad_euler[:, 3:].norm(dim=-1))
            trans.append(grad_direction[:, :3].norm(dim=-1))
            length.append(vec[keep, s, :3].norm(dim=-1))
    if not rot:
        raise SystemExit("no valid weak pose in the caches")
    return dict(rotation=torch.cat(rot), direction=torch.cat(trans), length=torch.cat(length))


def main():
    a, model = parse_pose_run(__doc__.splitlines()[0], "train_cache.h5 files with weak poses")
    g = prior_gradients(model, a.caches)
    opts = model.opts
    ts = opts.pose_translation_scale
    direction = float(g["direction"].mean()) * ts  # on the raw translation, w_t = 1
    print(
        f"{a.run}: {len(g['rotation'])} sources with a valid weak pose; the run's rotation factor "
        f"{opts.pose_rotation_scale}, w_r {opts.w_rot}, w_t {opts.w_trans}; predicted |t| median "
        f"{float(g['length'].median()):.3f} (the network's units)"
    )
    print(f"mean |gradient| on the raw output at weight 1: direction term {direction:.4f} (translation factor {ts})")
    print(f"| rotation factor | Euler term at w_r 1 | w_r | Euler at w_r / direction at w_t {opts.w_trans} |")
    print("|---|---|---|---|")
    for rs in ROTATION_SCALES:
        euler = float(g["rotation"].mean()) * rs
        for wr in ROTATION_WEIGHTS:
            print(f"| {rs} | {euler:.4f} | {wr:g} | {wr * euler / (opts.w_trans * direction):.2f} |")


if __name__ == "__main__":
    main()
